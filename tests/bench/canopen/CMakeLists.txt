# CANopen figures: SDO round trips per second and CSP cycle jitter of 7 axes on the virtual
# bus with its 1 Mbit/s timing model. Run build/bin/canopen_bench; it prints its figures.
if(TARGET canopen_bench)
  return()  # already added (tests/sdk/canopen adds it until tests/bench lists canopen)
endif()
add_executable(canopen_bench canopen_bench.cpp)
target_link_libraries(canopen_bench PRIVATE cellvisor::canopen benchmark::benchmark)
cellvisor_warnings(canopen_bench)
