cellvisor_gtest(packml_test SOURCES packml_test.cpp LIBS cellvisor::supervisor)
cellvisor_gtest(supervisor_test SOURCES supervisor_test.cpp LIBS cellvisor::supervisor)
add_dependencies(supervisor_test sim_device)
