# cellvisor::can — CAN frames and buses (virtual, SocketCAN, socketcand), candump logs, the hub.
add_library(cellvisor_can STATIC
  src/frame.cpp
  src/bus.cpp
  src/virtual_bus.cpp
  src/socketcan_bus.cpp
  src/socketcand_bus.cpp
  src/socketcand_protocol.cpp
  src/hub.cpp
  src/log.cpp)
add_library(cellvisor::can ALIAS cellvisor_can)
set_target_properties(cellvisor_can PROPERTIES EXPORT_NAME can)
target_include_directories(cellvisor_can PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(cellvisor_can PUBLIC cellvisor::sdk)
cellvisor_warnings(cellvisor_can)
install(TARGETS cellvisor_can EXPORT cellvisorTargets)
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})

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
if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  # The project's warning set has GCC-only spellings (-Wshadow=local).
  target_compile_options(cellvisor_can PRIVATE -Wno-unknown-warning-option)
  target_compile_options(cellvisor-canhub PRIVATE -Wno-unknown-warning-option)
endif()
