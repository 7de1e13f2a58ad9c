# Load client for the control API (also speaks Redis inline PING, for the comparison script).
add_executable(bench_api_load api_load.cpp)
target_link_libraries(bench_api_load PRIVATE cellvisor::sdk)
cellvisor_warnings(bench_api_load)
