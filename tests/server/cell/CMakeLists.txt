cellvisor_gtest(cell_loader_test SOURCES cell_loader_test.cpp LIBS cellvisor::cell)
cellvisor_gtest(cell_analysis_test SOURCES cell_analysis_test.cpp LIBS cellvisor::cell cellvisor::petri)
cellvisor_gtest(cell_files_test SOURCES cell_files_test.cpp LIBS cellvisor::cell)
# tests/CMakeLists.txt does not descend into tests/fuzz; the cell loader fuzz target's corpus
# replay is built with the cell tests.
add_subdirectory(${PROJECT_SOURCE_DIR}/tests/fuzz/cell ${PROJECT_BINARY_DIR}/tests/fuzz/cell)
