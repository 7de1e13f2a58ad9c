# Fuzz target of the SDO state machines (client and server). Every build replays the seed
# corpus and mutations of it as a plain test; with clang and -DCELLVISOR_FUZZ=ON it is also a
# libFuzzer program: `canopen_fuzz_sdo tests/fuzz/canopen/corpus/sdo -max_total_time=60`.
cellvisor_gtest(canopen_fuzz_sdo_replay SOURCES replay_test.cpp fuzz_sdo.cpp
                LIBS cellvisor::canopen TIMEOUT 60 LABELS fuzz)
target_compile_definitions(canopen_fuzz_sdo_replay PRIVATE
  CELLVISOR_FUZZ_CORPUS="${CMAKE_CURRENT_SOURCE_DIR}/corpus/sdo")
if(CELLVISOR_FUZZ AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_executable(canopen_fuzz_sdo fuzz_sdo.cpp)
  target_link_libraries(canopen_fuzz_sdo PRIVATE cellvisor::canopen)
  target_compile_options(canopen_fuzz_sdo PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(canopen_fuzz_sdo PRIVATE -fsanitize=fuzzer,address,undefined)
  cellvisor_warnings(canopen_fuzz_sdo)
endif()
