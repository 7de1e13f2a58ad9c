cellvisor_gtest(can_frame_tests SOURCES frame_tests.cpp LIBS cellvisor::can TIMEOUT 30)
cellvisor_gtest(can_virtual_bus_tests SOURCES virtual_bus_tests.cpp LIBS cellvisor::can TIMEOUT 30)
