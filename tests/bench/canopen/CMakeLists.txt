# CANopen figures: SDO round trips per second and CSP cycle jitter of 7 axes on the virtual
# bus with its 1 Mbit/s timing model. Run build/bin/canopen_bench; it prints its figures.
if(NOT TARGET canopen_bench)  # tests/sdk/canopen added it until tests/bench listed canopen
  add_executable(canopen_bench canopen_bench.cpp)
  target_link_libraries(canopen_bench PRIVATE cellvisor::canopen benchmark::benchmark)
  cellvisor_warnings(canopen_bench)
endif()

# The CSP stream and SDO round trips over a real cellvisor-canhub process, drives in a
# cellvisor-drive-sim process, idle and with a busy neighbour. Prints its figures. With
# --bus socketcan:vcan0 it runs on the kernel's SocketCAN instead: vm_bench.sh runs it so in the
# QEMU guest of tests/vm (scripts/bench.sh runs both).
if(TARGET cellvisor-canhub AND TARGET cellvisor-drive-sim)
  add_executable(canopen_hub_bench canopen_hub_bench.cpp)
  target_link_libraries(canopen_hub_bench PRIVATE cellvisor::canopen)
  target_compile_definitions(canopen_hub_bench PRIVATE CELLVISOR_CANHUB="$<TARGET_FILE:cellvisor-canhub>"
                               CELLVISOR_DRIVE_SIM="$<TARGET_FILE:cellvisor-drive-sim>")
  target_include_directories(canopen_hub_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests/sdk/canopen)
  add_dependencies(canopen_hub_bench cellvisor-canhub cellvisor-drive-sim)
  cellvisor_warnings(canopen_hub_bench)
endif()
