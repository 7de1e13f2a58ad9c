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

# Test folders mirror the rooms: tests/sdk/<part>, tests/server/<part>, tests/plugins/<name>,
# tests/integration, tests/vm; tests/bench holds the benchmarks.
foreach(dir sdk/can sdk/canopen sdk/kinematics sdk/dds sdk/core server/petri server/cell server/plugin_host
            server/supervisor server/app server/api server/journal plugins integration out_of_tree vm web)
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
