# server/bus: the cell on the data bus (cellvisord --dds), and the handovers of a line of cells.
# Their types are generated from idl/CellBus.idl with ROS 2 type names (fastddsgen -typeros2);
# the IDL is installed with the SDK so that other programs can read the topics.
find_package(fastcdr REQUIRED)
find_package(fastrtps 2.9 REQUIRED)
find_program(CELLVISOR_FASTDDSGEN fastddsgen REQUIRED)
find_package(spdlog REQUIRED)

set(gen_dir ${CMAKE_CURRENT_BINARY_DIR}/generated)
set(gen_sources ${gen_dir}/CellBus.cxx ${gen_dir}/CellBusPubSubTypes.cxx)
add_custom_command(
  OUTPUT ${gen_sources} ${gen_dir}/CellBus.h ${gen_dir}/CellBusPubSubTypes.h
  COMMAND ${CMAKE_COMMAND} -E make_directory ${gen_dir}
  COMMAND ${CELLVISOR_FASTDDSGEN} -typeros2 -replace -d ${gen_dir} ${CMAKE_CURRENT_SOURCE_DIR}/idl/CellBus.idl
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/idl/CellBus.idl
  COMMENT "fastddsgen CellBus.idl"
  VERBATIM)
add_library(cellvisor_bus_types STATIC ${gen_sources})
target_include_directories(cellvisor_bus_types PUBLIC ${gen_dir})
target_link_libraries(cellvisor_bus_types PUBLIC fastrtps fastcdr)
set_target_properties(cellvisor_bus_types PROPERTIES POSITION_INDEPENDENT_CODE ON)

add_library(cellvisor_bus src/cell_bus.cpp src/line.cpp)
add_library(cellvisor::bus ALIAS cellvisor_bus)
target_include_directories(cellvisor_bus PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(cellvisor_bus PUBLIC cellvisor::supervisor PRIVATE cellvisor_bus_types
  cellvisor::devhost spdlog::spdlog)
cellvisor_warnings(cellvisor_bus)
install(FILES idl/CellBus.idl DESTINATION ${CMAKE_INSTALL_DATADIR}/cellvisor/idl)
