cellvisor_gtest(packml_test SOURCES packml_test.cpp LIBS cellvisor::supervisor)
cellvisor_gtest(supervisor_test SOURCES supervisor_test.cpp LIBS cellvisor::supervisor)
add_dependencies(supervisor_test sim_device)
cellvisor_gtest(supervisor_reload_test SOURCES reload_test.cpp LIBS cellvisor::supervisor)
add_dependencies(supervisor_reload_test sim_device)
# tests/support/virtual_time.hpp
target_include_directories(supervisor_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_include_directories(supervisor_reload_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
