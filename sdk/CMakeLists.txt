# The SDK core: the device contract, header-only, what every plugin links.
add_library(cellvisor_sdk INTERFACE)
add_library(cellvisor::sdk ALIAS cellvisor_sdk)
set_target_properties(cellvisor_sdk PROPERTIES EXPORT_NAME sdk)
target_include_directories(cellvisor_sdk INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(cellvisor_sdk INTERFACE cxx_std_20)
target_link_libraries(cellvisor_sdk INTERFACE nlohmann_json::nlohmann_json Boost::headers Threads::Threads)
target_compile_definitions(cellvisor_sdk INTERFACE BOOST_ASIO_NO_DEPRECATED)
install(TARGETS cellvisor_sdk EXPORT cellvisorTargets)
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})

# Field libraries, one target each (cellvisor::can, cellvisor::canopen, cellvisor::kinematics, ...).
set(CELLVISOR_SDK_PARTS "can;canopen;kinematics;design;dds" CACHE STRING "SDK field libraries to build")
foreach(part ${CELLVISOR_SDK_PARTS})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${part}/CMakeLists.txt)
    add_subdirectory(${part})
  endif()
endforeach()
