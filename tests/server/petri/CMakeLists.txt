cellvisor_gtest(test_petri_net
  SOURCES test_net.cpp
  LIBS cellvisor::petri
  TIMEOUT 60
  LABELS petri)
