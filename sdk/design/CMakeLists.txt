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
# The files are read with the kinematics library's located JSON helpers
# (cellvisor/kinematics/located_json.hpp): one way of checking JSON for both.

find_package(CLI11 CONFIG REQUIRED)
add_executable(cellvisor-design tools/cellvisor_design.cpp)
target_link_libraries(cellvisor-design PRIVATE cellvisor::design CLI11::CLI11)
cellvisor_warnings(cellvisor-design)
# Under mpirun the tool shares its evaluations between ranks (Open MPI from Debian,
# scripts/setup.sh installs it); without MPI it runs on threads only. The sanitizer build leaves
# MPI out: LeakSanitizer reports Open MPI's own allocations, and the MPI test is not run there.
if(NOT CELLVISOR_SANITIZE)
  find_package(MPI COMPONENTS CXX QUIET)
endif()
if(MPI_CXX_FOUND)
  target_sources(cellvisor-design PRIVATE tools/mpi_evaluators.cpp)
  target_link_libraries(cellvisor-design PRIVATE MPI::MPI_CXX)
  target_compile_definitions(cellvisor-design PRIVATE CELLVISOR_DESIGN_MPI=1)
  set(CELLVISOR_DESIGN_MPI ON CACHE INTERNAL "cellvisor-design is built with MPI")
  find_program(CELLVISOR_MPIRUN NAMES mpirun)
else()
  set(CELLVISOR_DESIGN_MPI OFF CACHE INTERNAL "cellvisor-design is built with MPI")
endif()
install(TARGETS cellvisor-design RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
