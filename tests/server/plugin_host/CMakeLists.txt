# Test plugins: real shared libraries, each broken in one way.
set(test_plugin_dir ${CMAKE_CURRENT_BINARY_DIR}/test_plugins)
foreach(p good wrong_abi throwing duplicate no_entry)
  add_library(test_plugin_${p} MODULE plugins/${p}.cpp)
  target_link_libraries(test_plugin_${p} PRIVATE cellvisor::sdk)
  set_target_properties(test_plugin_${p} PROPERTIES PREFIX "" OUTPUT_NAME "cellvisor_test_${p}"
    LIBRARY_OUTPUT_DIRECTORY ${test_plugin_dir} CXX_VISIBILITY_PRESET hidden)
  cellvisor_warnings(test_plugin_${p})
endforeach()
cellvisor_gtest(plugin_registry_test SOURCES plugin_registry_test.cpp
  LIBS cellvisor::plugin_host cellvisor::supervisor)
target_compile_definitions(plugin_registry_test PRIVATE TEST_PLUGIN_DIR="${test_plugin_dir}")
add_dependencies(plugin_registry_test test_plugin_good test_plugin_wrong_abi test_plugin_throwing
  test_plugin_duplicate test_plugin_no_entry)

# A device that gets stuck on purpose (execute() spinning, status() blocking) for the watchdog's
# tests, in a folder of its own so that only those tests load it.
add_library(test_plugin_stall MODULE plugins/stall.cpp)
target_link_libraries(test_plugin_stall PRIVATE cellvisor::sdk)
set_target_properties(test_plugin_stall PROPERTIES PREFIX "" OUTPUT_NAME "cellvisor_test_stall"
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/stall_plugin CXX_VISIBILITY_PRESET hidden
  VISIBILITY_INLINES_HIDDEN ON)
cellvisor_warnings(test_plugin_stall)
