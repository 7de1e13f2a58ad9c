find_package(spdlog REQUIRED)
add_library(cellvisor_supervisor src/packml.cpp src/supervisor.cpp src/watchdog.cpp)
add_library(cellvisor::supervisor ALIAS cellvisor_supervisor)
target_include_directories(cellvisor_supervisor PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(cellvisor_supervisor PUBLIC cellvisor::sdk cellvisor::petri cellvisor::cell
  cellvisor::plugin_host PRIVATE cellvisor::devhost spdlog::spdlog)
cellvisor_warnings(cellvisor_supervisor)
