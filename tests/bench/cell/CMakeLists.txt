add_executable(bench_cell cell_bench.cpp)
target_link_libraries(bench_cell PRIVATE cellvisor::supervisor)
target_compile_definitions(bench_cell PRIVATE CELLVISOR_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  CELLVISOR_PLUGIN_DIR="${CELLVISOR_PLUGIN_OUTPUT_DIR}")
add_dependencies(bench_cell sim_device)
cellvisor_warnings(bench_cell)
