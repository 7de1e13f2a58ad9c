add_library(cellvisor_plugin_host src/plugin_registry.cpp src/device_thread.cpp)
add_library(cellvisor::plugin_host ALIAS cellvisor_plugin_host)
target_include_directories(cellvisor_plugin_host PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
find_package(Threads REQUIRED)
find_package(spdlog REQUIRED)
target_link_libraries(cellvisor_plugin_host PUBLIC cellvisor::sdk Threads::Threads PRIVATE ${CMAKE_DL_LIBS} spdlog::spdlog)
target_compile_definitions(cellvisor_plugin_host PRIVATE CELLVISOR_PLUGIN_REL_DIR="${CELLVISOR_PLUGIN_INSTALL_DIR}")
cellvisor_warnings(cellvisor_plugin_host)
# A program that loads plugins exports its symbols, so that the plugins' copies of Boost.Asio's
# vague-linkage state bind to the program's own: one Asio in the process (plugin.hpp).
target_link_options(cellvisor_plugin_host INTERFACE "LINKER:--export-dynamic")
