# Installs cellvisor into a scratch prefix, builds docs/examples/hello_plugin against it as a
# plugin author would, and runs a one-device cell with the installed cellvisord.
add_test(NAME out_of_tree_plugin
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/hello_plugin_test.sh ${PROJECT_BINARY_DIR}
          ${PROJECT_SOURCE_DIR}/docs/examples/hello_plugin ${CMAKE_CURRENT_BINARY_DIR}/work)
set_tests_properties(out_of_tree_plugin PROPERTIES TIMEOUT 600 LABELS "slow")
