find_package(GTest REQUIRED)

# cellvisor_gtest(name SOURCES a.cpp b.cpp LIBS x y [LABELS l]): one test binary, one ctest entry.
function(cellvisor_gtest name)
  cmake_parse_arguments(A "" "TIMEOUT" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${A_SOURCES})
  target_link_libraries(${name} PRIVATE GTest::gtest GTest::gtest_main GTest::gmock ${A_LIBS})
  target_compile_definitions(${name} PRIVATE
    CELLVISOR_SOURCE_DIR="${PROJECT_SOURCE_DIR}" CELLVISOR_BINARY_DIR="${PROJECT_BINARY_DIR}"
    CELLVISOR_PLUGIN_DIR="${CELLVISOR_PLUGIN_OUTPUT_DIR}")
  cellvisor_warnings(${name})
  add_test(NAME ${name} COMMAND ${name})
  if(NOT A_TIMEOUT)
    set(A_TIMEOUT 300)
  endif()
  set_tests_properties(${name} PROPERTIES TIMEOUT ${A_TIMEOUT})
  if(A_LABELS)
    set_tests_properties(${name} PROPERTIES LABELS "${A_LABELS}")
  endif()
endfunction()

# cellvisor_fuzz_target(name SOURCE fuzz.cpp CORPUS dir LIBS x y [LABELS l] [INCLUDES dirs]
#                       [DEPENDS targets] [REPLAY replay.cpp] [REPLAY_NAME test]): a fuzz target.
# Every build replays its seed corpus as a plain test (NAME_corpus, through
# tests/fuzz/can/replay_corpus_test.cpp unless REPLAY names another driver); with clang and
# -DCELLVISOR_FUZZ=ON it is also the libFuzzer program NAME, which tests/fuzz/run.sh builds and
# runs (see docs/fuzzing.md).
function(cellvisor_fuzz_target name)
  cmake_parse_arguments(A "" "SOURCE;CORPUS;REPLAY;REPLAY_NAME" "LIBS;LABELS;INCLUDES;DEPENDS" ${ARGN})
  if(NOT A_REPLAY)
    set(A_REPLAY ${PROJECT_SOURCE_DIR}/tests/fuzz/can/replay_corpus_test.cpp)
  endif()
  if(NOT A_REPLAY_NAME)
    set(A_REPLAY_NAME ${name}_corpus)
  endif()
  cellvisor_gtest(${A_REPLAY_NAME} SOURCES ${A_REPLAY} ${A_SOURCE} LIBS ${A_LIBS} TIMEOUT 120
                  LABELS fuzz ${A_LABELS})
  target_compile_definitions(${A_REPLAY_NAME} PRIVATE CELLVISOR_FUZZ_CORPUS="${A_CORPUS}")
  set(programs ${A_REPLAY_NAME})
  if(CELLVISOR_FUZZ AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    add_executable(${name} ${A_SOURCE})
    target_link_libraries(${name} PRIVATE ${A_LIBS})
    target_compile_definitions(${name} PRIVATE
      CELLVISOR_SOURCE_DIR="${PROJECT_SOURCE_DIR}" CELLVISOR_PLUGIN_DIR="${CELLVISOR_PLUGIN_OUTPUT_DIR}")
    target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
    cellvisor_warnings(${name})
    target_compile_options(${name} PRIVATE -Wno-unknown-warning-option)  # gcc's names, for clang
    list(APPEND programs ${name})
  endif()
  foreach(p ${programs})
    if(A_INCLUDES)
      target_include_directories(${p} PRIVATE ${A_INCLUDES})
    endif()
    if(A_DEPENDS)
      add_dependencies(${p} ${A_DEPENDS})
    endif()
  endforeach()
endfunction()

# Test folders mirror the rooms: tests/sdk/<part>, tests/server/<part>, tests/plugins/<name>,
# tests/integration, tests/vm; tests/bench holds the benchmarks.
foreach(dir sdk/can sdk/canopen sdk/kinematics sdk/design sdk/dds sdk/core server/petri server/cell server/plugin_host server/devhost
            server/bus server/supervisor server/app server/api server/journal plugins integration out_of_tree vm web)
  if(dir MATCHES "^sdk/(.*)$" AND NOT CMAKE_MATCH_1 STREQUAL "core" AND NOT CMAKE_MATCH_1 IN_LIST CELLVISOR_SDK_PARTS)
    continue()
  endif()
  if(dir STREQUAL "vm" AND NOT "can" IN_LIST CELLVISOR_SDK_PARTS)
    continue()
  endif()
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()

if(CELLVISOR_BUILD_BENCH)
  add_subdirectory(bench)
endif()
