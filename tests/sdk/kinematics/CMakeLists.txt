# KDL is a test-only cross-check; the library itself uses Eigen alone.
find_package(orocos_kdl REQUIRED)

foreach(t model dynamics ik trajectory calibration cli parallel)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${t}_test.cpp)
    cellvisor_gtest(kinematics_${t}_test SOURCES ${t}_test.cpp LIBS cellvisor::kinematics TIMEOUT 120)
  endif()
endforeach()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/kdl_test.cpp)
  cellvisor_gtest(kinematics_kdl_test SOURCES kdl_test.cpp LIBS cellvisor::kinematics ${orocos_kdl_LIBRARIES} TIMEOUT 60)
  target_include_directories(kinematics_kdl_test PRIVATE ${orocos_kdl_INCLUDE_DIRS})
endif()
if(TARGET kinematics_cli_test)
  add_dependencies(kinematics_cli_test cellvisor-kin)
  target_compile_definitions(kinematics_cli_test PRIVATE CELLVISOR_KIN_EXE="$<TARGET_FILE:cellvisor-kin>")
endif()
# tests/CMakeLists.txt does not descend into tests/fuzz; the loaders' fuzz targets' corpus
# replays are built with the kinematics tests.
add_subdirectory(${PROJECT_SOURCE_DIR}/tests/fuzz/kinematics ${PROJECT_BINARY_DIR}/tests/fuzz/kinematics)
