# Fuzz targets of sdk/can. Every build runs each target over its seed corpus as a plain test;
# with clang and -DCELLVISOR_FUZZ=ON the targets are also built as libFuzzer programs
# (can_fuzz_frame, can_fuzz_socketcand), to run as `can_fuzz_frame corpus/frame -max_total_time=60`.
foreach(target frame socketcand)
  cellvisor_gtest(can_fuzz_${target}_corpus SOURCES replay_corpus_test.cpp fuzz_${target}.cpp
                  LIBS cellvisor::can TIMEOUT 60 LABELS fuzz)
  target_compile_definitions(can_fuzz_${target}_corpus PRIVATE
    CELLVISOR_FUZZ_CORPUS="${CMAKE_CURRENT_SOURCE_DIR}/corpus/${target}")
  if(CELLVISOR_FUZZ AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    add_executable(can_fuzz_${target} fuzz_${target}.cpp)
    target_link_libraries(can_fuzz_${target} PRIVATE cellvisor::can)
    target_compile_options(can_fuzz_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(can_fuzz_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
    cellvisor_warnings(can_fuzz_${target})
    target_compile_options(can_fuzz_${target} PRIVATE -Wno-unknown-warning-option)
  endif()
endforeach()
