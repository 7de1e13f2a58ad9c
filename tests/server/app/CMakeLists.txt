# The cellvisord program as a user runs it: a real process on the bundled cells.
cellvisor_gtest(cellvisord_run_test SOURCES cellvisord_run_test.cpp LIBS nlohmann_json::nlohmann_json)
target_include_directories(cellvisord_run_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
add_dependencies(cellvisord_run_test cellvisord sim_device)
# cellvisord in real time with a device that gets stuck: the watchdog, the API and SIGTERM.
cellvisor_gtest(cellvisord_stall_test SOURCES cellvisord_stall_test.cpp LIBS cellvisor::api TIMEOUT 120
  LABELS integration)
target_include_directories(cellvisord_stall_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(cellvisord_stall_test PRIVATE
  STALL_PLUGIN_DIR="$<TARGET_FILE_DIR:test_plugin_stall>")
add_dependencies(cellvisord_stall_test cellvisord sim_device test_plugin_stall)
# Exit codes, the tokens file, plugin folders and cells with mistakes, on real files.
cellvisor_gtest(cellvisord_files_test SOURCES cellvisord_files_test.cpp LIBS cellvisor::api nlohmann_json::nlohmann_json)
target_include_directories(cellvisord_files_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(cellvisord_files_test PRIVATE
  TEST_PLUGIN_DIR="${PROJECT_BINARY_DIR}/tests/server/plugin_host/test_plugins")
add_dependencies(cellvisord_files_test cellvisord sim_device test_plugin_good)
if(TARGET modular_robot)
  add_dependencies(cellvisord_files_test modular_robot)
endif()
