# Fuzz target of the PNML reader (and of the analysis and engine on what it accepts). Every
# build replays the seed corpus tests/fuzz/corpus/pnml as a plain test (petri_fuzz_pnml_corpus,
# built by the normal compiler); with clang and -DCELLVISOR_FUZZ=ON it is also a libFuzzer
# program: `petri_fuzz_pnml tests/fuzz/corpus/pnml -max_total_time=20`.
cellvisor_gtest(petri_fuzz_pnml_corpus
  SOURCES ${PROJECT_SOURCE_DIR}/tests/fuzz/can/replay_corpus_test.cpp fuzz_pnml.cpp
  LIBS cellvisor::petri TIMEOUT 120 LABELS "fuzz;petri")
target_compile_definitions(petri_fuzz_pnml_corpus PRIVATE
  CELLVISOR_FUZZ_CORPUS="${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/pnml")
if(CELLVISOR_FUZZ AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_executable(petri_fuzz_pnml fuzz_pnml.cpp)
  target_link_libraries(petri_fuzz_pnml PRIVATE cellvisor::petri)
  target_compile_options(petri_fuzz_pnml PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(petri_fuzz_pnml PRIVATE -fsanitize=fuzzer,address,undefined)
  cellvisor_warnings(petri_fuzz_pnml)
  target_compile_options(petri_fuzz_pnml PRIVATE -Wno-unknown-warning-option)
endif()
