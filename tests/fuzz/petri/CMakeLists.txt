# Fuzz target of the PNML reader (and of the analysis and engine on what it accepts).
cellvisor_fuzz_target(petri_fuzz_pnml SOURCE fuzz_pnml.cpp
  CORPUS ${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/pnml LIBS cellvisor::petri LABELS petri)
