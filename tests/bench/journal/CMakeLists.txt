# Journal figures: events appended per second (synchronous normal and full) and the time of a
# filtered journal.query. Run build/bin/bench_journal; it prints its figures.
add_executable(bench_journal journal_bench.cpp)
target_link_libraries(bench_journal PRIVATE cellvisor::journal)
cellvisor_warnings(bench_journal)
