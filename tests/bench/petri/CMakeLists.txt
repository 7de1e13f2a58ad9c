add_executable(bench_petri_fire bench_fire.cpp)
target_link_libraries(bench_petri_fire PRIVATE cellvisor::petri benchmark::benchmark)
cellvisor_warnings(bench_petri_fire)

add_executable(bench_petri_analysis bench_analysis.cpp)
target_link_libraries(bench_petri_analysis PRIVATE cellvisor::petri)
cellvisor_warnings(bench_petri_analysis)
