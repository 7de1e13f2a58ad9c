add_library(cellvisor_petri
  src/net.cpp)
add_library(cellvisor::petri ALIAS cellvisor_petri)
target_include_directories(cellvisor_petri PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_compile_features(cellvisor_petri PUBLIC cxx_std_20)
cellvisor_warnings(cellvisor_petri)
