# Needs the kinematics library.
if(NOT TARGET cellvisor_kinematics)
  return()
endif()

cellvisor_add_library(design
  src/task.cpp
  src/space.cpp
  src/evaluate.cpp
  src/optimize.cpp)
target_link_libraries(cellvisor_design PUBLIC cellvisor::kinematics)
# The files are read with the kinematics library's located JSON helpers (one way of checking
# JSON for both); they are private to the two libraries.
target_include_directories(cellvisor_design PRIVATE ${PROJECT_SOURCE_DIR}/sdk/kinematics/src)

find_package(CLI11 CONFIG REQUIRED)
add_executable(cellvisor-design tools/cellvisor_design.cpp)
target_link_libraries(cellvisor-design PRIVATE cellvisor::design CLI11::CLI11)
target_include_directories(cellvisor-design PRIVATE ${PROJECT_SOURCE_DIR}/sdk/kinematics/src)
cellvisor_warnings(cellvisor-design)
install(TARGETS cellvisor-design RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
