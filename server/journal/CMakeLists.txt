# The event journal: every event of every run of cellvisord, in one SQLite file.
# Not exported with the SDK: it stores the supervisor's events (cellvisor::supervisor is a
# server library), so it is built like the other server libraries.
find_package(SQLite3 REQUIRED)
add_library(cellvisor_journal src/journal.cpp)
add_library(cellvisor::journal ALIAS cellvisor_journal)
target_include_directories(cellvisor_journal PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(cellvisor_journal PUBLIC cellvisor::supervisor PRIVATE SQLite::SQLite3)
cellvisor_warnings(cellvisor_journal)
