# Fuzz target of the cell loader (cell_fuzz_load): a cell JSON from bytes through the schema and
# the semantic checks.
cellvisor_fuzz_target(cell_fuzz_load SOURCE fuzz_load.cpp
  CORPUS ${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/cell_load LIBS cellvisor::cell)
