cellvisor_gtest(api_unit_test SOURCES api_unit_test.cpp LIBS cellvisor::api TIMEOUT 30 LABELS api)
target_include_directories(api_unit_test PRIVATE ${PROJECT_SOURCE_DIR}/server/api/src)

# tests/CMakeLists.txt does not descend into tests/fuzz; the API fuzz targets' corpus replays
# are added from here so every build runs them.
add_subdirectory(${PROJECT_SOURCE_DIR}/tests/fuzz/api ${PROJECT_BINARY_DIR}/tests/fuzz/api)
