# The CANopen device plugins from their shared libraries, in the supervisor, in virtual time.
if(NOT TARGET linear_stage)
  return()
endif()
cellvisor_gtest(linear_stage_test SOURCES linear_stage_test.cpp
  LIBS cellvisor::supervisor cellvisor::plugin_host cellvisor::canopen)
add_dependencies(linear_stage_test linear_stage sim_device)
# The test's own virtual buses (listeners, drives it owns) are the plugins' wires because the
# program exports its symbols, as every program linking cellvisor::plugin_host does; see
# sdk/can/src/virtual_bus.cpp.
target_include_directories(linear_stage_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)

if(TARGET modular_robot)
  cellvisor_gtest(tool_path_test SOURCES tool_path_test.cpp
    ${PROJECT_SOURCE_DIR}/plugins/modular_robot/tool_path.cpp LIBS cellvisor::kinematics)
  target_include_directories(tool_path_test PRIVATE ${PROJECT_SOURCE_DIR}/plugins)
  cellvisor_gtest(modular_robot_test SOURCES modular_robot_test.cpp
    LIBS cellvisor::supervisor cellvisor::plugin_host cellvisor::canopen cellvisor::kinematics)
  add_dependencies(modular_robot_test modular_robot sim_device)
  target_include_directories(modular_robot_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
endif()

if(TARGET modular_robot)
  # The light-machining cell on the CANopen plugins, cellvisord as a separate process.
  cellvisor_gtest(light_machining_modular_test SOURCES light_machining_modular_test.cpp
    LIBS nlohmann_json::nlohmann_json TIMEOUT 600)
  target_include_directories(light_machining_modular_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  add_dependencies(light_machining_modular_test cellvisord modular_robot linear_stage sim_device)
endif()

if(TARGET dds_sensor)
  # dds_sensor on real DDS traffic, in real time: its simulation, cellvisor-dds in another
  # process, and cellvisord's event transitions.
  cellvisor_gtest(dds_sensor_test SOURCES dds_sensor_test.cpp
    LIBS cellvisor::supervisor cellvisor::plugin_host cellvisor::canopen TIMEOUT 120)
  add_dependencies(dds_sensor_test dds_sensor sim_device cellvisor-dds cellvisord)
  target_include_directories(dds_sensor_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  # As for dds_test (tests/sdk/dds): a mismatch inside libfastrtps that ASan would stop on.
  set_property(TEST dds_sensor_test PROPERTY ENVIRONMENT_MODIFICATION
               "ASAN_OPTIONS=string_append::new_delete_type_mismatch=0")
endif()

if(TARGET modular_robot AND TARGET cellvisor-canhub AND TARGET cellvisor-drive-sim)
  # The modular cell on a real socketcand bus: cellvisord, a cellvisor-canhub and eight
  # cellvisor-drive-sim processes, in real time.
  cellvisor_gtest(canopen_hub_cell_test SOURCES canopen_hub_cell_test.cpp
    LIBS nlohmann_json::nlohmann_json cellvisor::api TIMEOUT 400)
  target_include_directories(canopen_hub_cell_test PRIVATE ${PROJECT_SOURCE_DIR}/tests
                             ${PROJECT_SOURCE_DIR}/tests/sdk/canopen ${PROJECT_SOURCE_DIR}/tests/integration)
  target_compile_definitions(canopen_hub_cell_test PRIVATE CELLVISOR_CANHUB="$<TARGET_FILE:cellvisor-canhub>"
                             CELLVISOR_DRIVE_SIM="$<TARGET_FILE:cellvisor-drive-sim>")
  add_dependencies(canopen_hub_cell_test cellvisord cellctl modular_robot linear_stage sim_device cellvisor-canhub
                   cellvisor-drive-sim)
endif()
if(TARGET linear_stage AND TARGET cellvisor-canhub AND TARGET cellvisor-drive-sim)
  # cellvisord killed mid-move and restarted, against a drive process on a socketcand hub.
  cellvisor_gtest(canopen_hub_resume_test SOURCES canopen_hub_resume_test.cpp
    LIBS nlohmann_json::nlohmann_json cellvisor::api TIMEOUT 300)
  target_include_directories(canopen_hub_resume_test PRIVATE ${PROJECT_SOURCE_DIR}/tests
                             ${PROJECT_SOURCE_DIR}/tests/sdk/canopen ${PROJECT_SOURCE_DIR}/tests/integration)
  target_compile_definitions(canopen_hub_resume_test PRIVATE CELLVISOR_CANHUB="$<TARGET_FILE:cellvisor-canhub>"
                             CELLVISOR_DRIVE_SIM="$<TARGET_FILE:cellvisor-drive-sim>")
  add_dependencies(canopen_hub_resume_test cellvisord linear_stage cellvisor-canhub cellvisor-drive-sim)
  # Real time against heartbeat timeouts, as canopen_hub_cell_test: alone. One drive and a 4 s
  # consumer time for a 1.5 s move leave room for a sanitizer build.
  # Plain build only, as canopen_hub_cell_test: a hub and drive processes in real time beside an
  # instrumented daemon on two cores.
  set_tests_properties(canopen_hub_resume_test PROPERTIES RUN_SERIAL TRUE LABELS nosan)
endif()
if(TARGET canopen_hub_cell_test)
  # Real time against heartbeat timeouts: alone, not beside the rest of the suite, and not in
  # the sanitizer build, whose instrumented daemon and eight drive processes cannot keep the
  # CSP stream's period on two cores.
  set_tests_properties(canopen_hub_cell_test PROPERTIES RUN_SERIAL TRUE LABELS nosan)
endif()

if(TARGET modular_robot AND TARGET dds_sensor)
  # Every bundled plugin's settings schema as the loader applies it, and docs/plugins.md's tables.
  cellvisor_gtest(plugin_settings_test SOURCES plugin_settings_test.cpp
    LIBS cellvisor::supervisor cellvisor::plugin_host cellvisor::canopen)
  add_dependencies(plugin_settings_test linear_stage modular_robot sim_device dds_sensor)
  target_include_directories(plugin_settings_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
endif()

if(TARGET modular_robot)
  # The CANopen plugins after a restart in process: outcomes from the drives' positions, and
  # the first motion after a resume starting from them.
  cellvisor_gtest(axes_resume_test SOURCES axes_resume_test.cpp
    LIBS cellvisor::supervisor cellvisor::plugin_host cellvisor::canopen)
  add_dependencies(axes_resume_test linear_stage modular_robot sim_device)
  target_include_directories(axes_resume_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  # modular_robot on a closed-chain assembly (Robot B), in process, in virtual time.
  cellvisor_gtest(demo_cell_unload_test SOURCES demo_cell_unload_test.cpp
    LIBS cellvisor::supervisor TIMEOUT 60)
  add_dependencies(demo_cell_unload_test modular_robot linear_stage)
  target_include_directories(demo_cell_unload_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  cellvisor_gtest(parallel_robot_test SOURCES parallel_robot_test.cpp
    LIBS cellvisor::supervisor cellvisor::plugin_host cellvisor::canopen cellvisor::kinematics TIMEOUT 600)
  add_dependencies(parallel_robot_test modular_robot)
  target_include_directories(parallel_robot_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
endif()

if(TARGET modular_robot)
  # The demo's default cell (both robots modular_robot, the stage a linear_stage), cellvisord
  # as a separate process.
  cellvisor_gtest(light_machining_real_test SOURCES light_machining_real_test.cpp
    LIBS nlohmann_json::nlohmann_json TIMEOUT 900)
  target_include_directories(light_machining_real_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  add_dependencies(light_machining_real_test cellvisord modular_robot linear_stage)
  # The 3-RPRS sliding robot's milling cell, the same way.
  cellvisor_gtest(sliding_machining_test SOURCES sliding_machining_test.cpp
    LIBS nlohmann_json::nlohmann_json TIMEOUT 600)
  target_include_directories(sliding_machining_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  add_dependencies(sliding_machining_test cellvisord modular_robot sim_device)
  # The 3-RRR planar robot's positioning cell, the same way.
  cellvisor_gtest(planar_positioning_test SOURCES planar_positioning_test.cpp
    LIBS nlohmann_json::nlohmann_json TIMEOUT 600)
  target_include_directories(planar_positioning_test PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  add_dependencies(planar_positioning_test cellvisord modular_robot sim_device)
endif()
