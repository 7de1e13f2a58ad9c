# Fuzz targets of the control API: the JSON-RPC request handler (api_fuzz_request) and the
# HTTP/WebSocket port (api_fuzz_http). Every build replays their seed corpora
# (tests/fuzz/corpus/api_request, tests/fuzz/corpus/api_http) as plain tests, linked without
# libFuzzer; with clang and -DCELLVISOR_FUZZ=ON they are also libFuzzer programs, which
# tests/fuzz/run.sh builds and runs.
foreach(target request http)
  set(corpus ${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/api_${target})
  cellvisor_gtest(api_fuzz_${target}_corpus
                  SOURCES ${PROJECT_SOURCE_DIR}/tests/fuzz/can/replay_corpus_test.cpp fuzz_${target}.cpp
                  LIBS cellvisor::api TIMEOUT 120 LABELS fuzz api)
  target_compile_definitions(api_fuzz_${target}_corpus PRIVATE CELLVISOR_FUZZ_CORPUS="${corpus}")
  target_include_directories(api_fuzz_${target}_corpus PRIVATE
    ${PROJECT_SOURCE_DIR}/server/api/src ${PROJECT_SOURCE_DIR}/tests)
  add_dependencies(api_fuzz_${target}_corpus sim_device)
  if(CELLVISOR_FUZZ AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    add_executable(api_fuzz_${target} fuzz_${target}.cpp)
    target_link_libraries(api_fuzz_${target} PRIVATE cellvisor::api)
    target_include_directories(api_fuzz_${target} PRIVATE ${PROJECT_SOURCE_DIR}/server/api/src ${PROJECT_SOURCE_DIR}/tests)
    target_compile_definitions(api_fuzz_${target} PRIVATE
      CELLVISOR_SOURCE_DIR="${PROJECT_SOURCE_DIR}" CELLVISOR_PLUGIN_DIR="${CELLVISOR_PLUGIN_OUTPUT_DIR}")
    target_compile_options(api_fuzz_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(api_fuzz_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
    cellvisor_warnings(api_fuzz_${target})
    add_dependencies(api_fuzz_${target} sim_device)
  endif()
endforeach()
