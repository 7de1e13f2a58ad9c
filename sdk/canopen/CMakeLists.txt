# cellvisor::canopen: the CANopen master (NMT, SDO, PDO, SYNC, heartbeat, EMCY), the CiA 402
# drive helper, a simulated CiA 402 drive and the EDS/DCF reader, on cellvisor::can buses.
cellvisor_add_library(canopen
  src/protocol.cpp
  src/pdo.cpp
  src/cia402.cpp
  src/object_dictionary.cpp
  src/simulated_drive.cpp
  src/master.cpp
  src/cia402_drive.cpp
  src/eds.cpp)
target_link_libraries(cellvisor_canopen PUBLIC cellvisor::sdk cellvisor::can)

find_package(CLI11 CONFIG REQUIRED)
add_executable(cellvisor-co tools/co.cpp)
target_link_libraries(cellvisor-co PRIVATE cellvisor::canopen CLI11::CLI11)
cellvisor_warnings(cellvisor-co)
add_executable(cellvisor-drive-sim tools/drive_sim.cpp)
target_link_libraries(cellvisor-drive-sim PRIVATE cellvisor::canopen CLI11::CLI11)
cellvisor_warnings(cellvisor-drive-sim)
install(TARGETS cellvisor-co cellvisor-drive-sim RUNTIME DESTINATION bin)
# The simulated drive's EDS, for configuration tools and cellvisor-co --eds.
install(FILES data/cellvisor-drive-sim.eds DESTINATION ${CMAKE_INSTALL_DATADIR}/cellvisor/eds)
