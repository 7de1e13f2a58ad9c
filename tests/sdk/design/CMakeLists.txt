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
