# cellvisor::can — CAN frames and buses (virtual, SocketCAN, socketcand), candump logs, the hub.
cellvisor_add_library(can
  src/frame.cpp
  src/bus.cpp
  src/virtual_bus.cpp
  src/socketcan_bus.cpp
  src/socketcand_bus.cpp
  src/socketcand_protocol.cpp
  src/hub.cpp
  src/log.cpp)
target_link_libraries(cellvisor_can PUBLIC cellvisor::sdk)

find_package(CLI11 CONFIG REQUIRED)
add_executable(cellvisor-canhub tools/canhub.cpp)
target_link_libraries(cellvisor-canhub PRIVATE cellvisor::can CLI11::CLI11)
cellvisor_warnings(cellvisor-canhub)
install(TARGETS cellvisor-canhub RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# Coverage instrumentation for the libFuzzer targets in tests/fuzz/can (clang only).
option(CELLVISOR_FUZZ "Build libFuzzer targets (needs clang)" OFF)
if(CELLVISOR_FUZZ AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  target_compile_options(cellvisor_can PRIVATE -fsanitize=fuzzer-no-link,address,undefined)
endif()
