# Fuzz target of the cell loader (cell_fuzz_load): a cell JSON from bytes through the schema and
# the semantic checks. Every build replays the seed corpus tests/fuzz/corpus/cell_load as a
# plain test (cell_fuzz_load_corpus); with clang and -DCELLVISOR_FUZZ=ON it is also a libFuzzer
# program, which tests/fuzz/run.sh builds and runs.
cellvisor_gtest(cell_fuzz_load_corpus
  SOURCES ${PROJECT_SOURCE_DIR}/tests/fuzz/can/replay_corpus_test.cpp fuzz_load.cpp
  LIBS cellvisor::cell TIMEOUT 120 LABELS fuzz)
target_compile_definitions(cell_fuzz_load_corpus PRIVATE
  CELLVISOR_FUZZ_CORPUS="${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/cell_load")
if(CELLVISOR_FUZZ AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_executable(cell_fuzz_load fuzz_load.cpp)
  target_link_libraries(cell_fuzz_load PRIVATE cellvisor::cell)
  target_compile_options(cell_fuzz_load PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(cell_fuzz_load PRIVATE -fsanitize=fuzzer,address,undefined)
  cellvisor_warnings(cell_fuzz_load)
  target_compile_options(cell_fuzz_load PRIVATE -Wno-unknown-warning-option)
endif()
