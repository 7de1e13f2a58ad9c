find_package(OpenSSL REQUIRED)
find_package(spdlog REQUIRED)
find_package(simdjson REQUIRED)
add_library(cellvisor_api src/tokens.cpp src/endpoint.cpp src/dispatcher.cpp src/server.cpp src/http.cpp src/client.cpp
  src/request_json.cpp)
add_library(cellvisor::api ALIAS cellvisor_api)
target_include_directories(cellvisor_api PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(cellvisor_api PUBLIC cellvisor::supervisor cellvisor::cell cellvisor::plugin_host
  cellvisor::journal OpenSSL::SSL OpenSSL::Crypto Threads::Threads PRIVATE spdlog::spdlog simdjson::simdjson)
target_compile_definitions(cellvisor_api PRIVATE CELLVISOR_VERSION="${PROJECT_VERSION}")
cellvisor_warnings(cellvisor_api)

