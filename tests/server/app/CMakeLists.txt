# The cellvisord program as a user runs it: a real process on the bundled cells.
cellvisor_gtest(cellvisord_run_test SOURCES cellvisord_run_test.cpp LIBS nlohmann_json::nlohmann_json)
target_include_directories(cellvisord_run_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
add_dependencies(cellvisord_run_test cellvisord sim_device)
