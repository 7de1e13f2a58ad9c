cellvisor_gtest(cell_loader_test SOURCES cell_loader_test.cpp LIBS cellvisor::cell)
cellvisor_gtest(cell_analysis_test SOURCES cell_analysis_test.cpp LIBS cellvisor::cell cellvisor::petri)
cellvisor_gtest(cell_files_test SOURCES cell_files_test.cpp LIBS cellvisor::cell)
