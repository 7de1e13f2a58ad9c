cellvisor_gtest(canopen_protocol_test
  SOURCES protocol_test.cpp od_test.cpp
  LIBS cellvisor::canopen
  TIMEOUT 60)
