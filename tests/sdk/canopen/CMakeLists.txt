cellvisor_gtest(canopen_protocol_test
  SOURCES protocol_test.cpp od_test.cpp
  LIBS cellvisor::canopen
  TIMEOUT 60)

cellvisor_gtest(canopen_eds_test
  SOURCES eds_test.cpp
  LIBS cellvisor::canopen
  TIMEOUT 60)

cellvisor_gtest(canopen_master_test
  SOURCES master_test.cpp drive_test.cpp sequence_test.cpp
  LIBS cellvisor::canopen
  TIMEOUT 120)

# Real processes on a real TCP hub: cellvisor-canhub (from sdk/can), cellvisor-drive-sim,
# cellvisor-co and python-can's socketcand client.
if(TARGET cellvisor-canhub)
  cellvisor_gtest(canopen_hub_test
    SOURCES hub_test.cpp
    LIBS cellvisor::canopen
    TIMEOUT 60)
  target_compile_definitions(canopen_hub_test PRIVATE
    CELLVISOR_CANHUB="$<TARGET_FILE:cellvisor-canhub>"
    CELLVISOR_DRIVE_SIM="$<TARGET_FILE:cellvisor-drive-sim>"
    CELLVISOR_CO="$<TARGET_FILE:cellvisor-co>")
  add_dependencies(canopen_hub_test cellvisor-canhub cellvisor-drive-sim cellvisor-co)
  target_compile_definitions(canopen_eds_test PRIVATE
    CELLVISOR_CANHUB="$<TARGET_FILE:cellvisor-canhub>"
    CELLVISOR_DRIVE_SIM="$<TARGET_FILE:cellvisor-drive-sim>"
    CELLVISOR_CO="$<TARGET_FILE:cellvisor-co>")
  add_dependencies(canopen_eds_test cellvisor-canhub cellvisor-drive-sim cellvisor-co)
endif()

# tests/CMakeLists.txt does not descend into tests/fuzz; the SDO fuzz target's replay test
# is added from here so every build runs it.
add_subdirectory(${PROJECT_SOURCE_DIR}/tests/fuzz/canopen ${PROJECT_BINARY_DIR}/tests/fuzz/canopen)
# tests/support/virtual_time.hpp
target_include_directories(canopen_eds_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_include_directories(canopen_master_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
