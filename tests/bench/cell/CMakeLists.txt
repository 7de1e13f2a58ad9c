add_executable(bench_cell cell_bench.cpp)
target_link_libraries(bench_cell PRIVATE cellvisor::supervisor)
target_compile_definitions(bench_cell PRIVATE CELLVISOR_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  CELLVISOR_PLUGIN_DIR="${CELLVISOR_PLUGIN_OUTPUT_DIR}")
add_dependencies(bench_cell sim_device)
cellvisor_warnings(bench_cell)

add_executable(bench_device_thread device_thread_bench.cpp)
find_package(spdlog REQUIRED)
target_link_libraries(bench_device_thread PRIVATE cellvisor::supervisor spdlog::spdlog)
target_compile_definitions(bench_device_thread PRIVATE STALL_PLUGIN="$<TARGET_FILE:test_plugin_stall>")
add_dependencies(bench_device_thread test_plugin_stall)
cellvisor_warnings(bench_device_thread)

if(TARGET modular_robot AND TARGET linear_stage)
  add_executable(bench_demo_cell demo_cell_bench.cpp)
  target_link_libraries(bench_demo_cell PRIVATE cellvisor::supervisor spdlog::spdlog)
  target_compile_definitions(bench_demo_cell PRIVATE CELLVISOR_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    CELLVISOR_PLUGIN_DIR="${CELLVISOR_PLUGIN_OUTPUT_DIR}")
  add_dependencies(bench_demo_cell modular_robot linear_stage)
  cellvisor_warnings(bench_demo_cell)
endif()
