cellvisor_gtest(api_unit_test SOURCES api_unit_test.cpp LIBS cellvisor::api TIMEOUT 30 LABELS api)
target_include_directories(api_unit_test PRIVATE ${PROJECT_SOURCE_DIR}/server/api/src)
