# Tests that need real SocketCAN run in a QEMU guest (run-in-vm.sh); ctest reports them as
# skipped (exit 77) where QEMU or the kernel cannot be had.
add_executable(can_socketcan_vm_tests socketcan_vm_tests.cpp)
target_link_libraries(can_socketcan_vm_tests PRIVATE cellvisor::can GTest::gtest GTest::gtest_main)
cellvisor_warnings(can_socketcan_vm_tests)

# cellvisor_vm_test(name TARGET program [STRIP] [COPY target-or-file ...] [DEPENDS target ...]
# [ARGS ...]): runs a test program inside the VM; COPY puts more programs (built targets or files,
# a file as SRC:DEST to choose where) next to it in /test; DEPENDS names targets a COPY names by
# file; STRIP drops the debug information of what goes into the guest.
function(cellvisor_vm_test name)
  cmake_parse_arguments(A "STRIP" "TARGET;TIMEOUT" "ARGS;COPY;DEPENDS" ${ARGN})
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
  foreach(d IN LISTS A_DEPENDS)
    add_dependencies(${A_TARGET} ${d})
  endforeach()
  set(strip)
  if(A_STRIP)
    set(strip --strip)
  endif()
  add_test(NAME ${name} COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run-in-vm.sh --timeout ${A_TIMEOUT} ${strip}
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

# The real cellvisord with the real CANopen plugins on vcan0 and vcan1 against cellvisor-drive-sim
# processes, in the guest, to Complete.
if(TARGET modular_robot AND TARGET linear_stage)
  add_executable(cellvisord_vm_tests cellvisord_vm_tests.cpp)
  target_link_libraries(cellvisord_vm_tests PRIVATE nlohmann_json::nlohmann_json GTest::gtest GTest::gtest_main)
  target_include_directories(cellvisord_vm_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  cellvisor_warnings(cellvisord_vm_tests)
  set(cell ${CMAKE_CURRENT_SOURCE_DIR}/cell)
  cellvisor_vm_test(vm_cellvisord_socketcan TARGET cellvisord_vm_tests STRIP TIMEOUT 240
                    COPY cellvisord cellvisor-drive-sim
                         $<TARGET_FILE:modular_robot>:/test/plugins/$<TARGET_FILE_NAME:modular_robot>
                         $<TARGET_FILE:linear_stage>:/test/plugins/$<TARGET_FILE_NAME:linear_stage>
                         ${cell}/vm-cell.json:/test/cell/vm-cell.json
                         ${cell}/assemblies/two_joint.json:/test/cell/assemblies/two_joint.json
                         ${PROJECT_SOURCE_DIR}/cells/modules/catalog.json:/test/cell/modules/catalog.json
                    DEPENDS modular_robot linear_stage
                    ARGS --gtest_brief=1 --gtest_color=no)
  # Not in the sanitizer build, as canopen_hub_cell_test: in the emulated guest the instrumented
  # daemon and three instrumented drive processes fall far behind the 50 Hz CSP stream, and
  # once a drive's SDO answer never came (5 s SDO timeout; whether a starved socket dropped
  # the frame is not yet known, docs/canopen.md). The plain build runs it.
  set_tests_properties(vm_cellvisord_socketcan PROPERTIES LABELS "vm;nosan")
endif()
