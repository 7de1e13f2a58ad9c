find_package(Eigen3 3.4 REQUIRED NO_MODULE)

cellvisor_add_library(kinematics
  src/pose.cpp
  src/catalog.cpp
  src/assembly.cpp
  src/model.cpp
  src/generate.cpp
  src/urdf.cpp
  src/kinematics.cpp
  src/dynamics.cpp
  src/ik.cpp
  src/closed_form_ik.cpp
  src/trajectory.cpp
  src/calibration.cpp
  src/parallel.cpp
  src/parallel_solvers.cpp
  src/located_json.cpp)
target_link_libraries(cellvisor_kinematics PUBLIC cellvisor::sdk Eigen3::Eigen)


find_package(CLI11 CONFIG REQUIRED)
add_executable(cellvisor-kin tools/cellvisor_kin.cpp)
target_link_libraries(cellvisor-kin PRIVATE cellvisor::kinematics CLI11::CLI11)
cellvisor_warnings(cellvisor-kin)
install(TARGETS cellvisor-kin RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
set_source_files_properties(src/dynamics.cpp src/kinematics.cpp PROPERTIES COMPILE_OPTIONS -O3)
