add_executable(bench_petri_fire bench_fire.cpp)
target_link_libraries(bench_petri_fire PRIVATE cellvisor::petri benchmark::benchmark)
cellvisor_warnings(bench_petri_fire)
