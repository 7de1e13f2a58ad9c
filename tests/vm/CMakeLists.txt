# Tests that need real SocketCAN run in a QEMU guest (run-in-vm.sh); ctest reports them as
# skipped (exit 77) where QEMU or the kernel cannot be had.
add_executable(can_socketcan_vm_tests socketcan_vm_tests.cpp)
target_link_libraries(can_socketcan_vm_tests PRIVATE cellvisor::can GTest::gtest GTest::gtest_main)
cellvisor_warnings(can_socketcan_vm_tests)

# cellvisor_vm_test(name TARGET program [COPY target-or-file ...] [ARGS ...]): runs a test
# program inside the VM; COPY puts more programs (built targets or files) next to it in /test.
function(cellvisor_vm_test name)
  cmake_parse_arguments(A "" "TARGET;TIMEOUT" "ARGS;COPY" ${ARGN})
  if(NOT A_TIMEOUT)
    set(A_TIMEOUT 180)
  endif()
  set(copies)
  foreach(c IN LISTS A_COPY)
    if(TARGET ${c})
      list(APPEND copies --copy $<TARGET_FILE:${c}>)
      add_dependencies(${A_TARGET} ${c})
    else()
      list(APPEND copies --copy ${c})
    endif()
  endforeach()
  add_test(NAME ${name} COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run-in-vm.sh --timeout ${A_TIMEOUT}
           ${copies} $<TARGET_FILE:${A_TARGET}> ${A_ARGS})
  # Alone: the emulated guest checks timing (heartbeats, SYNC), which a host busy with other
  # tests would starve.
  set_tests_properties(${name} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT ${A_TIMEOUT} LABELS vm RUN_SERIAL TRUE
                       ENVIRONMENT "CELLVISOR_VM_TIMEOUT=${A_TIMEOUT}")
endfunction()

cellvisor_vm_test(vm_can_socketcan TARGET can_socketcan_vm_tests COPY cellvisor-canhub ARGS --gtest_brief=1 --gtest_color=no)

# The CANopen master against cellvisor-drive-sim, a separate process, on vcan0; cellvisor-co too.
add_executable(canopen_vm_tests canopen_vm_tests.cpp)
target_link_libraries(canopen_vm_tests PRIVATE cellvisor::canopen GTest::gtest GTest::gtest_main)
cellvisor_warnings(canopen_vm_tests)
cellvisor_vm_test(vm_canopen_socketcan TARGET canopen_vm_tests
                  COPY cellvisor-drive-sim cellvisor-co ${PROJECT_SOURCE_DIR}/sdk/canopen/data/cellvisor-drive-sim.eds
                  ARGS --gtest_brief=1 --gtest_color=no)
