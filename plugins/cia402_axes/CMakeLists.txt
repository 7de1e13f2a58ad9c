# The CiA 402 axis group the CANopen device plugins share (bus, master, drives, simulation).
if(NOT "canopen" IN_LIST CELLVISOR_SDK_PARTS)
  return()
endif()
add_library(cellvisor_plugin_axes STATIC cia402_axes.cpp)
target_include_directories(cellvisor_plugin_axes PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(cellvisor_plugin_axes PUBLIC cellvisor::sdk cellvisor::canopen)
cellvisor_warnings(cellvisor_plugin_axes)
