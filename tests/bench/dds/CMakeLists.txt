add_executable(bench_devhost devhost_bench.cpp)
find_package(spdlog REQUIRED)
target_link_libraries(bench_devhost PRIVATE cellvisor::supervisor cellvisor::devhost
  cellvisor_devhost_types spdlog::spdlog)
target_compile_definitions(bench_devhost PRIVATE STALL_PLUGIN="$<TARGET_FILE:test_plugin_stall>"
  DEVHOST_PROGRAM="$<TARGET_FILE:cellvisor-devhost>")
add_dependencies(bench_devhost test_plugin_stall cellvisor-devhost)
cellvisor_warnings(bench_devhost)

add_executable(bench_line line_bench.cpp)
target_link_libraries(bench_line PRIVATE cellvisor::bus cellvisor::supervisor spdlog::spdlog)
target_compile_definitions(bench_line PRIVATE SIM_DEVICE_PLUGIN="$<TARGET_FILE:sim_device>")
add_dependencies(bench_line sim_device)
cellvisor_warnings(bench_line)
