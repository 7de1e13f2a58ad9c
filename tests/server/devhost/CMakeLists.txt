# Device hosts: cellvisor-devhost as a real process over Fast DDS, alone (devhost_link_test, the
# wire from this side) and under the real cellvisord (remote hosts, process hosts that crash,
# abort and hang). Each test has a DDS domain of its own.
set(DEVHOST_IT_DEPS cellvisord cellvisor-devhost sim_device)
cellvisor_gtest(devhost_link_test SOURCES devhost_link_test.cpp LIBS cellvisor::devhost
  TIMEOUT 180 LABELS integration devhost)
target_include_directories(devhost_link_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
add_dependencies(devhost_link_test ${DEVHOST_IT_DEPS})

foreach(t remote isolation)
  cellvisor_gtest(devhost_${t}_test SOURCES devhost_${t}_test.cpp LIBS cellvisor::api
    TIMEOUT 300 LABELS integration devhost)
  target_include_directories(devhost_${t}_test PRIVATE ${PROJECT_SOURCE_DIR}/tests
    ${PROJECT_SOURCE_DIR}/tests/integration)
  add_dependencies(devhost_${t}_test ${DEVHOST_IT_DEPS})
endforeach()
add_dependencies(devhost_isolation_test test_plugin_stall)
target_compile_definitions(devhost_isolation_test PRIVATE
  STALL_PLUGIN_DIR="${PROJECT_BINARY_DIR}/tests/server/plugin_host/stall_plugin")
# Alone: it starts process hosts again and again, each found on DDS within its 10 s attach
# timeout, which two cores busy with other tests' daemons and browsers would stretch.
set_tests_properties(devhost_isolation_test PROPERTIES RUN_SERIAL TRUE)
# Not yet run under the sanitizers: real-time hosts and supervisors in separate processes, as
# canopen_hub_cell_test (docs/distributed.md). Fast DDS needs ASan's new_delete_type_mismatch
# check off (tests/sdk/dds) when they are.
foreach(t link remote isolation)
  set_property(TEST devhost_${t}_test APPEND PROPERTY LABELS nosan)
  set_property(TEST devhost_${t}_test PROPERTY ENVIRONMENT_MODIFICATION
               "ASAN_OPTIONS=string_append::new_delete_type_mismatch=0")
endforeach()
