# The Petri-net engine: pure (no I/O besides the PNML reader and writer), a value type the
# supervisor drives, and the analysis that proves a cell's net sound before it moves.
find_package(pugixml 1.11 REQUIRED)
add_library(cellvisor_petri STATIC
  src/net.cpp
  src/state_space.cpp
  src/symmetry.cpp
  src/coverability.cpp
  src/structure.cpp
  src/analysis.cpp
  src/report.cpp
  src/pnml.cpp)
add_library(cellvisor::petri ALIAS cellvisor_petri)
set_target_properties(cellvisor_petri PROPERTIES EXPORT_NAME petri)
target_include_directories(cellvisor_petri PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_compile_features(cellvisor_petri PUBLIC cxx_std_20)
target_link_libraries(cellvisor_petri PUBLIC nlohmann_json::nlohmann_json PRIVATE pugixml::pugixml)
cellvisor_warnings(cellvisor_petri)
install(TARGETS cellvisor_petri EXPORT cellvisorTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
