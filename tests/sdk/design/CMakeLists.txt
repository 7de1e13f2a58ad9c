foreach(t task evaluate optimize)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${t}_test.cpp)
    cellvisor_gtest(design_${t}_test SOURCES ${t}_test.cpp LIBS cellvisor::design TIMEOUT 300)
    target_include_directories(design_${t}_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  endif()
endforeach()
if(TARGET design_task_test AND TARGET cellvisor_cell)
  # The schemas of the task and inventory files are checked against the shipped files with the
  # cell loader's validator (when the server is built).
  target_link_libraries(design_task_test PRIVATE cellvisor::cell)
  target_compile_definitions(design_task_test PRIVATE CELLVISOR_HAVE_CELL_SCHEMA=1)
endif()
# The tool and cellvisord on what it writes, as separate processes.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.cpp AND TARGET cellvisord AND TARGET modular_robot)
  cellvisor_gtest(design_cli_test SOURCES cli_test.cpp LIBS nlohmann_json::nlohmann_json TIMEOUT 900)
  target_include_directories(design_cli_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  add_dependencies(design_cli_test cellvisor-design cellvisor-kin cellvisord modular_robot linear_stage sim_device)
  target_compile_definitions(design_cli_test PRIVATE CELLVISOR_DESIGN_EXE="$<TARGET_FILE:cellvisor-design>")
endif()
# Under Open MPI's mpirun, ranks as separate processes (only when the tool is built with MPI).
# Not under the sanitizers: Open MPI's own allocations are reported as leaks.
if(TARGET cellvisor-design AND CELLVISOR_DESIGN_MPI AND CELLVISOR_MPIRUN)
  cellvisor_gtest(design_mpi_test SOURCES mpi_test.cpp LIBS nlohmann_json::nlohmann_json
    TIMEOUT 600 LABELS "design;nosan")
  target_include_directories(design_mpi_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  add_dependencies(design_mpi_test cellvisor-design)
  target_compile_definitions(design_mpi_test PRIVATE CELLVISOR_DESIGN_EXE="$<TARGET_FILE:cellvisor-design>"
    CELLVISOR_MPIRUN="${CELLVISOR_MPIRUN}")
endif()
