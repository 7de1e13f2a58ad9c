cellvisor_add_plugin(sim_device sim_device.cpp)
