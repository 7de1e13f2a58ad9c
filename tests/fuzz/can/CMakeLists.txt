# Fuzz targets of sdk/can: CAN frame text and log lines (can_fuzz_frame), the socketcand
# stream (can_fuzz_socketcand).
foreach(target frame socketcand)
  cellvisor_fuzz_target(can_fuzz_${target} SOURCE fuzz_${target}.cpp
    CORPUS ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${target} LIBS cellvisor::can)
endforeach()
