# Fuzz target of the SDO state machines (client and server). Its replay test runs the seed
# corpus and mutations of it.
cellvisor_fuzz_target(canopen_fuzz_sdo SOURCE fuzz_sdo.cpp CORPUS ${CMAKE_CURRENT_SOURCE_DIR}/corpus/sdo
  LIBS cellvisor::canopen REPLAY replay_test.cpp REPLAY_NAME canopen_fuzz_sdo_replay)
