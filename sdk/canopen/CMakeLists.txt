# cellvisor::canopen: the CANopen master (NMT, SDO, PDO, SYNC, heartbeat, EMCY), the CiA 402
# drive helper and a simulated CiA 402 drive, on cellvisor::can buses.
add_library(cellvisor_canopen STATIC
  src/protocol.cpp
  src/pdo.cpp
  src/cia402.cpp
  src/object_dictionary.cpp
  src/simulated_drive.cpp
  src/master.cpp
  src/cia402_drive.cpp)
add_library(cellvisor::canopen ALIAS cellvisor_canopen)
set_target_properties(cellvisor_canopen PROPERTIES EXPORT_NAME canopen)
target_include_directories(cellvisor_canopen PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(cellvisor_canopen PUBLIC cellvisor::sdk)
if(TARGET cellvisor::can)
  target_link_libraries(cellvisor_canopen PUBLIC cellvisor::can)
else()
  # Until sdk/can builds its library, only its header is needed.
  target_include_directories(cellvisor_canopen PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/../can/include>)
endif()
cellvisor_warnings(cellvisor_canopen)
install(TARGETS cellvisor_canopen EXPORT cellvisorTargets)
install(DIRECTORY include/ DESTINATION include)

find_package(CLI11 CONFIG REQUIRED)
add_executable(cellvisor-co tools/co.cpp)
target_link_libraries(cellvisor-co PRIVATE cellvisor::canopen CLI11::CLI11)
cellvisor_warnings(cellvisor-co)
add_executable(cellvisor-drive-sim tools/drive_sim.cpp)
target_link_libraries(cellvisor-drive-sim PRIVATE cellvisor::canopen CLI11::CLI11)
cellvisor_warnings(cellvisor-drive-sim)
install(TARGETS cellvisor-co cellvisor-drive-sim RUNTIME DESTINATION bin)
