# Test plugins: real shared libraries, each broken in one way.
set(test_plugin_dir ${CMAKE_CURRENT_BINARY_DIR}/test_plugins)
foreach(p good wrong_abi old_abi abi5 settings throwing duplicate no_entry hidden_asio)
  add_library(test_plugin_${p} MODULE plugins/${p}.cpp)
  target_link_libraries(test_plugin_${p} PRIVATE cellvisor::sdk)
  set_target_properties(test_plugin_${p} PROPERTIES PREFIX "" OUTPUT_NAME "cellvisor_test_${p}"
    LIBRARY_OUTPUT_DIRECTORY ${test_plugin_dir})
  cellvisor_warnings(test_plugin_${p})
endforeach()
target_link_options(test_plugin_hidden_asio PRIVATE
  "LINKER:--version-script=${CMAKE_CURRENT_SOURCE_DIR}/plugins/entry_only.map")
cellvisor_gtest(plugin_registry_test SOURCES plugin_registry_test.cpp
  LIBS cellvisor::plugin_host cellvisor::supervisor)
target_compile_definitions(plugin_registry_test PRIVATE TEST_PLUGIN_DIR="${test_plugin_dir}")
add_dependencies(plugin_registry_test test_plugin_good test_plugin_wrong_abi test_plugin_old_abi test_plugin_abi5 test_plugin_settings test_plugin_throwing
  test_plugin_duplicate test_plugin_no_entry test_plugin_hidden_asio)

# A plugin doing its own Asio socket I/O, built like every bundled plugin, run inside the real
# daemon as a separate process.
cellvisor_add_plugin(test_socket_io NO_INSTALL plugins/socket_io.cpp)
set_target_properties(test_socket_io PROPERTIES OUTPUT_NAME "cellvisor_test_socket_io"
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/socket_io_plugin)
cellvisor_gtest(plugin_async_io_test SOURCES plugin_async_io_test.cpp LIBS nlohmann_json::nlohmann_json)
target_include_directories(plugin_async_io_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(plugin_async_io_test PRIVATE
  TEST_PLUGIN_DIR="${CMAKE_CURRENT_BINARY_DIR}/socket_io_plugin")
add_dependencies(plugin_async_io_test cellvisord test_socket_io)

# A program that loads plugins but forgot --export-dynamic: it builds the loader from source
# instead of linking cellvisor::plugin_host, and must refuse a plugin it cannot share Asio with.
find_package(spdlog REQUIRED)
cellvisor_gtest(plugin_host_without_exports_test SOURCES plugin_host_without_exports_test.cpp
  ${PROJECT_SOURCE_DIR}/server/plugin_host/src/plugin_registry.cpp LIBS cellvisor::sdk spdlog::spdlog ${CMAKE_DL_LIBS})
target_include_directories(plugin_host_without_exports_test PRIVATE ${PROJECT_SOURCE_DIR}/server/plugin_host/include)
target_compile_definitions(plugin_host_without_exports_test PRIVATE
  CELLVISOR_PLUGIN_REL_DIR="${CELLVISOR_PLUGIN_INSTALL_DIR}"
  TEST_PLUGIN_DIR="${CMAKE_CURRENT_BINARY_DIR}/socket_io_plugin")
add_dependencies(plugin_host_without_exports_test test_socket_io)

# A device that gets stuck on purpose (execute() spinning, status() blocking) for the watchdog's
# tests, in a folder of its own so that only those tests load it.
add_library(test_plugin_stall MODULE plugins/stall.cpp)
target_link_libraries(test_plugin_stall PRIVATE cellvisor::sdk)
set_target_properties(test_plugin_stall PROPERTIES PREFIX "" OUTPUT_NAME "cellvisor_test_stall"
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/stall_plugin)
cellvisor_warnings(test_plugin_stall)
