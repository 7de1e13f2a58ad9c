# The cell on the data bus: the real cellvisord with --dds, read by a subscriber written against
# Fast DDS's own API with types built by hand from the documentation.
find_package(fastrtps 2.9 REQUIRED)
cellvisor_gtest(cell_bus_test SOURCES cell_bus_test.cpp LIBS cellvisor::api fastrtps
  TIMEOUT 180 LABELS integration dds)
target_include_directories(cell_bus_test PRIVATE ${PROJECT_SOURCE_DIR}/tests
  ${PROJECT_SOURCE_DIR}/tests/integration)
add_dependencies(cell_bus_test cellvisord modular_robot sim_device)
# Fast DDS needs ASan's new_delete_type_mismatch check off (tests/sdk/dds).
set_property(TEST cell_bus_test PROPERTY ENVIRONMENT_MODIFICATION
             "ASAN_OPTIONS=string_append::new_delete_type_mismatch=0")

# DDS Security on the bus: a PKI made with openssl, a secure cellvisord and watcher, and a
# participant without security that must see nothing.
cellvisor_gtest(cell_bus_security_test SOURCES cell_bus_security_test.cpp LIBS cellvisor::api
  fastrtps TIMEOUT 180 LABELS integration dds)
target_include_directories(cell_bus_security_test PRIVATE ${PROJECT_SOURCE_DIR}/tests
  ${PROJECT_SOURCE_DIR}/tests/integration)
add_dependencies(cell_bus_security_test cellvisord modular_robot sim_device)
set_property(TEST cell_bus_security_test PROPERTY ENVIRONMENT_MODIFICATION
             "ASAN_OPTIONS=string_append::new_delete_type_mismatch=0")
