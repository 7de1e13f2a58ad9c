if(NOT TARGET cellvisor_dds)
  return()
endif()
find_package(fastcdr CONFIG REQUIRED)
# fastcdr (Fast DDS's own CDR library) is the independent reference for Reading's bytes.
cellvisor_gtest(dds_test SOURCES dds_test.cpp LIBS cellvisor::dds fastcdr TIMEOUT 120)
add_dependencies(dds_test cellvisor-dds)
