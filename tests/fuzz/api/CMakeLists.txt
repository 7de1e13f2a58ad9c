# Fuzz targets of the control API: the JSON-RPC request handler (api_fuzz_request) and the
# HTTP/WebSocket port (api_fuzz_http), on the API test cell with sim_device.
foreach(target request http)
  cellvisor_fuzz_target(api_fuzz_${target} SOURCE fuzz_${target}.cpp
    CORPUS ${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/api_${target} LIBS cellvisor::api LABELS api
    INCLUDES ${PROJECT_SOURCE_DIR}/server/api/src ${PROJECT_SOURCE_DIR}/tests DEPENDS sim_device)
endforeach()
