cellvisor_gtest(cell_loader_test SOURCES cell_loader_test.cpp LIBS cellvisor::cell)
