# The dashboard in headless Chromium (Debian's chromium, driven by playwright-core from web/'s
# npm packages) against a real cellvisord; skipped (77) where either is missing.
find_program(CELLVISOR_NODE node)
if(CELLVISOR_NODE)
  add_test(NAME web_dashboard COMMAND ${CELLVISOR_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/dashboard.test.mjs)
  set_tests_properties(web_dashboard PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120 LABELS "web;integration"
                       ENVIRONMENT "CELLVISOR_BUILD_DIR=${PROJECT_BINARY_DIR}")
endif()
