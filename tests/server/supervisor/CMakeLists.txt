cellvisor_gtest(packml_test SOURCES packml_test.cpp LIBS cellvisor::supervisor)
cellvisor_gtest(supervisor_test SOURCES supervisor_test.cpp LIBS cellvisor::supervisor)
add_dependencies(supervisor_test sim_device)
cellvisor_gtest(supervisor_reload_test SOURCES reload_test.cpp LIBS cellvisor::supervisor)
add_dependencies(supervisor_reload_test sim_device)
# tests/support/virtual_time.hpp
target_include_directories(supervisor_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_include_directories(supervisor_reload_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
# Real time, real device threads and the stall test plugin of tests/server/plugin_host.
cellvisor_gtest(supervisor_watchdog_test SOURCES watchdog_test.cpp LIBS cellvisor::supervisor TIMEOUT 120)
target_include_directories(supervisor_watchdog_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(supervisor_watchdog_test PRIVATE STALL_PLUGIN="$<TARGET_FILE:test_plugin_stall>")
add_dependencies(supervisor_watchdog_test test_plugin_stall sim_device)
