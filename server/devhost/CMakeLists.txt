# server/devhost: device hosts. The library holds the DDS link both ends speak and the
# supervisor's proxy of a hosted device (HostedDevice); cellvisor-devhost is the host program,
# one device plugin in its own process, served over Fast DDS.
find_package(fastcdr REQUIRED)
find_package(fastrtps 2.9 REQUIRED)
find_program(CELLVISOR_FASTDDSGEN fastddsgen REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 CONFIG REQUIRED)

# The message type, generated from its IDL at build time.
set(gen_dir ${CMAKE_CURRENT_BINARY_DIR}/generated)
set(gen_sources ${gen_dir}/HostMessage.cxx ${gen_dir}/HostMessagePubSubTypes.cxx)
add_custom_command(
  OUTPUT ${gen_sources} ${gen_dir}/HostMessage.h ${gen_dir}/HostMessagePubSubTypes.h
  COMMAND ${CMAKE_COMMAND} -E make_directory ${gen_dir}
  COMMAND ${CELLVISOR_FASTDDSGEN} -replace -d ${gen_dir} ${CMAKE_CURRENT_SOURCE_DIR}/idl/HostMessage.idl
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/idl/HostMessage.idl
  COMMENT "fastddsgen HostMessage.idl"
  VERBATIM)
add_library(cellvisor_devhost_types STATIC ${gen_sources})
target_include_directories(cellvisor_devhost_types PUBLIC ${gen_dir})
target_link_libraries(cellvisor_devhost_types PUBLIC fastrtps fastcdr)
set_target_properties(cellvisor_devhost_types PROPERTIES POSITION_INDEPENDENT_CODE ON)

add_library(cellvisor_devhost src/link.cpp src/hosted_device.cpp)
add_library(cellvisor::devhost ALIAS cellvisor_devhost)
target_include_directories(cellvisor_devhost PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(cellvisor_devhost PUBLIC cellvisor::sdk PRIVATE cellvisor_devhost_types
  spdlog::spdlog)
cellvisor_warnings(cellvisor_devhost)

add_executable(cellvisor-devhost src/devhost_main.cpp src/host.cpp)
target_link_libraries(cellvisor-devhost PRIVATE cellvisor::devhost cellvisor::plugin_host
  cellvisor::cell cellvisor::supervisor CLI11::CLI11 spdlog::spdlog)
cellvisor_warnings(cellvisor-devhost)
install(TARGETS cellvisor-devhost RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES idl/HostMessage.idl DESTINATION ${CMAKE_INSTALL_DATADIR}/cellvisor/idl)
