cellvisor_gtest(test_petri_net
  SOURCES test_net.cpp
  LIBS cellvisor::petri
  TIMEOUT 60
  LABELS petri)

cellvisor_gtest(test_petri_analysis
  SOURCES test_analysis.cpp
  LIBS cellvisor::petri
  TIMEOUT 300
  LABELS petri)

cellvisor_gtest(test_petri_pnml
  SOURCES test_pnml.cpp
  LIBS cellvisor::petri
  TIMEOUT 60
  LABELS petri)

cellvisor_gtest(test_petri_property
  SOURCES test_property.cpp test_mcc.cpp
  LIBS cellvisor::petri
  TIMEOUT 300
  LABELS petri)

# tests/CMakeLists.txt does not descend into tests/fuzz; the PNML fuzz target's corpus test
# is built from here.
add_subdirectory(${PROJECT_SOURCE_DIR}/tests/fuzz/petri ${PROJECT_BINARY_DIR}/tests/fuzz/petri)
