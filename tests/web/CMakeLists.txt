# The dashboard in headless Chromium (Debian's chromium, driven by playwright-core from web/'s
# npm packages) and headless Firefox ESR (Debian's firefox-esr, driven by puppeteer-core over
# WebDriver BiDi, on an Xvfb display of its own for its WebGL) against a real cellvisord serving
# the bundle; each skipped (77) where its browser or npm package is missing or the dashboard was
# not built. Screenshots: tests/web/screenshots/ of the build tree.
find_program(CELLVISOR_NODE node)
if(CELLVISOR_NODE)
  add_test(NAME web_dashboard COMMAND ${CELLVISOR_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/dashboard.test.mjs)
  set_tests_properties(web_dashboard PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 180 LABELS "web;integration"
                       ENVIRONMENT "CELLVISOR_BUILD_DIR=${PROJECT_BINARY_DIR}")
  # The real-stack cell in real time (three CSP streams of simulated drives) beside a software-
  # rendering browser: alone, and not in the sanitizer build, whose instrumented daemon cannot
  # keep the streams' periods on two cores with Chromium beside it.
  add_test(NAME web_dashboard_3d COMMAND ${CELLVISOR_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/dashboard_3d.test.mjs)
  set_tests_properties(web_dashboard_3d PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 900 RUN_SERIAL TRUE
                       LABELS "web;integration;nosan" ENVIRONMENT "CELLVISOR_BUILD_DIR=${PROJECT_BINARY_DIR}")
  # The CANopen cell in real time (Robot A's seven simulated drives streamed in CSP at 250 Hz,
  # the stage's drive) beside a software-rendering Firefox: alone, and not in the sanitizer
  # build, whose instrumented daemon cannot keep the stream's period with the browser beside it.
  add_test(NAME web_dashboard_firefox COMMAND ${CELLVISOR_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/firefox.test.mjs)
  set_tests_properties(web_dashboard_firefox PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300 RUN_SERIAL TRUE
                       LABELS "web;integration;nosan" ENVIRONMENT "CELLVISOR_BUILD_DIR=${PROJECT_BINARY_DIR}")
endif()
