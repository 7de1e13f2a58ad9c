cellvisor_gtest(can_frame_tests SOURCES frame_tests.cpp LIBS cellvisor::can TIMEOUT 30)
cellvisor_gtest(can_virtual_bus_tests SOURCES virtual_bus_tests.cpp LIBS cellvisor::can TIMEOUT 30)
cellvisor_gtest(can_socketcand_protocol_tests SOURCES socketcand_protocol_tests.cpp LIBS cellvisor::can TIMEOUT 30)
cellvisor_gtest(can_log_tests SOURCES log_tests.cpp LIBS cellvisor::can TIMEOUT 30)
cellvisor_gtest(can_hub_tests SOURCES hub_tests.cpp LIBS cellvisor::can TIMEOUT 90)
target_compile_definitions(can_hub_tests PRIVATE CELLVISOR_CANHUB="$<TARGET_FILE:cellvisor-canhub>")
add_dependencies(can_hub_tests cellvisor-canhub)

# tests/CMakeLists.txt does not descend into tests/fuzz; the CAN fuzz targets' corpus tests
# are added from here so the suite always runs them.
add_subdirectory(${PROJECT_SOURCE_DIR}/tests/fuzz/can ${PROJECT_BINARY_DIR}/tests/fuzz/can)
