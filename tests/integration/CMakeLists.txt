# Integration tests: real processes over real sockets.

# The control API against a running cellvisord (files api_*).
set(API_IT_DEPS cellvisord sim_device)
foreach(t methods wire events limits http hostile)
  cellvisor_gtest(api_${t}_test SOURCES api_${t}_test.cpp LIBS cellvisor::api TIMEOUT 120 LABELS integration api)
  add_dependencies(api_${t}_test ${API_IT_DEPS})
endforeach()
cellvisor_gtest(api_docs_test SOURCES api_docs_test.cpp LIBS cellvisor::api TIMEOUT 60 LABELS integration api)
add_dependencies(api_docs_test ${API_IT_DEPS})
cellvisor_gtest(api_cellctl_test SOURCES api_cellctl_test.cpp LIBS cellvisor::api TIMEOUT 60 LABELS integration api)
add_dependencies(api_cellctl_test ${API_IT_DEPS} cellctl)

cellvisor_gtest(api_reload_test SOURCES api_reload_test.cpp LIBS cellvisor::api TIMEOUT 120 LABELS integration api)
add_dependencies(api_reload_test ${API_IT_DEPS} test_plugin_good cellctl)
target_include_directories(api_reload_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(api_reload_test PRIVATE
  TEST_PLUGIN_DIR="${PROJECT_BINARY_DIR}/tests/server/plugin_host/test_plugins")

# A raw-line session from a Python client (standard library only), the way a script would.
find_program(CELLVISOR_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(CELLVISOR_PYTHON3)
  add_test(NAME api_python_session
    COMMAND ${CELLVISOR_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/api_python_session.py
            ${PROJECT_BINARY_DIR}/bin/cellvisord ${CMAKE_CURRENT_SOURCE_DIR}/api_cell.json)
  set_tests_properties(api_python_session PROPERTIES TIMEOUT 60 LABELS "integration;api")
endif()
add_dependencies(api_http_test cellvisor_web)

# device.model of the real-stack cell's robots against the SDK's models of the same assemblies.
if(TARGET modular_robot AND TARGET linear_stage)
  cellvisor_gtest(api_model_test SOURCES api_model_test.cpp LIBS cellvisor::api cellvisor::kinematics
    TIMEOUT 120 LABELS integration api)
  add_dependencies(api_model_test cellvisord modular_robot linear_stage)
endif()

# The event journal of a running cellvisord, read back with SQLite on its own.
find_package(SQLite3 REQUIRED)
cellvisor_gtest(journal_daemon_test SOURCES journal_daemon_test.cpp
  LIBS cellvisor::api cellvisor::journal SQLite::SQLite3 TIMEOUT 180 LABELS integration journal)
target_include_directories(journal_daemon_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
add_dependencies(journal_daemon_test ${API_IT_DEPS} cellctl)

# The files a cell names (FIFOs, devices, huge files, symlinks) against a running cellvisord.
cellvisor_gtest(daemon_files_test SOURCES daemon_files_test.cpp LIBS cellvisor::api TIMEOUT 120 LABELS integration)
add_dependencies(daemon_files_test ${API_IT_DEPS})

# cell.new_run: fresh batches over the real API, each a run of its own in the journal.
cellvisor_gtest(api_new_run_test SOURCES api_new_run_test.cpp
  LIBS cellvisor::api SQLite::SQLite3 TIMEOUT 120 LABELS integration api journal)
target_include_directories(api_new_run_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
add_dependencies(api_new_run_test ${API_IT_DEPS} cellctl)

# cellvisord killed with SIGKILL mid-run and restarted on its journal: the run resumes.
cellvisor_gtest(crash_resume_test SOURCES crash_resume_test.cpp
  LIBS cellvisor::api SQLite::SQLite3 TIMEOUT 360 LABELS integration journal)
target_include_directories(crash_resume_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
add_dependencies(crash_resume_test ${API_IT_DEPS})

# A line of two cells over DDS, each its own cellvisord: every workpiece handed over once, with
# each supervisor killed once and resumed.
cellvisor_gtest(line_test SOURCES line_test.cpp
  LIBS cellvisor::api SQLite::SQLite3 TIMEOUT 300 LABELS integration journal dds)
target_include_directories(line_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
add_dependencies(line_test ${API_IT_DEPS})
# Fast DDS needs ASan's new_delete_type_mismatch check off (tests/sdk/dds).
set_property(TEST line_test PROPERTY ENVIRONMENT_MODIFICATION
             "ASAN_OPTIONS=string_append::new_delete_type_mismatch=0")
