# Fuzz target of the journal reader (journal_fuzz_read): a journal file from bytes opened, its
# runs and events read, its unfinished run found. Every build replays the seed corpus
# tests/fuzz/corpus/journal_read as a plain test (journal_fuzz_read_corpus); with clang and
# -DCELLVISOR_FUZZ=ON it is also a libFuzzer program, which tests/fuzz/run.sh builds and runs.
cellvisor_gtest(journal_fuzz_read_corpus
  SOURCES ${PROJECT_SOURCE_DIR}/tests/fuzz/can/replay_corpus_test.cpp fuzz_read.cpp
  LIBS cellvisor::journal TIMEOUT 120 LABELS fuzz)
target_compile_definitions(journal_fuzz_read_corpus PRIVATE
  CELLVISOR_FUZZ_CORPUS="${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/journal_read")
if(CELLVISOR_FUZZ AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_executable(journal_fuzz_read fuzz_read.cpp)
  target_link_libraries(journal_fuzz_read PRIVATE cellvisor::journal)
  target_compile_options(journal_fuzz_read PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(journal_fuzz_read PRIVATE -fsanitize=fuzzer,address,undefined)
  cellvisor_warnings(journal_fuzz_read)
  target_compile_options(journal_fuzz_read PRIVATE -Wno-unknown-warning-option)
endif()
