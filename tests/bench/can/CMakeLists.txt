add_executable(bench_can bench_can.cpp)
target_link_libraries(bench_can PRIVATE cellvisor::can benchmark::benchmark)
cellvisor_warnings(bench_can)
