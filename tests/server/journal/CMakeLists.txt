find_package(SQLite3 REQUIRED)
# The journal on real SQLite files; the test reads them back with SQLite on its own too.
cellvisor_gtest(journal_test SOURCES journal_test.cpp LIBS cellvisor::journal SQLite::SQLite3)
add_subdirectory(${PROJECT_SOURCE_DIR}/tests/fuzz/journal ${PROJECT_BINARY_DIR}/tests/fuzz/journal)
