cellvisor_gtest(canopen_protocol_test
  SOURCES protocol_test.cpp od_test.cpp
  LIBS cellvisor::canopen
  TIMEOUT 60)

cellvisor_gtest(canopen_master_test
  SOURCES master_test.cpp drive_test.cpp
  LIBS cellvisor::canopen
  TIMEOUT 120)
