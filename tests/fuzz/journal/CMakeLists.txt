# Fuzz target of the journal reader (journal_fuzz_read): a journal file from bytes opened, its
# runs and events read, its unfinished run found.
cellvisor_fuzz_target(journal_fuzz_read SOURCE fuzz_read.cpp
  CORPUS ${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/journal_read LIBS cellvisor::journal)
