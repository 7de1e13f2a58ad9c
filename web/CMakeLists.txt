# The operator dashboard: web/index.html and web/src/ bundled by Vite with three.js and dagre from
# web/node_modules (npm ci from the committed package-lock.json; scripts/setup.sh runs it) into
# share/cellvisor/web of the build tree, which cellvisord --http serves and the install copies.
# Nothing is fetched at build or run time. Without Node.js or without web/node_modules the
# product still builds: build_dashboard.cmake writes a page that says the dashboard was not
# built and why, and tries again at the next build.
set(web_out ${CMAKE_BINARY_DIR}/${CELLVISOR_WEB_INSTALL_DIR})
set(web_stamp ${CMAKE_CURRENT_BINARY_DIR}/dashboard.stamp)
find_program(CELLVISOR_NODE_FOR_WEB node)
file(GLOB web_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/* ${CMAKE_CURRENT_SOURCE_DIR}/public/*)
add_custom_command(OUTPUT ${web_stamp}
  COMMAND ${CMAKE_COMMAND} -DNODE=${CELLVISOR_NODE_FOR_WEB} -DWEB_DIR=${CMAKE_CURRENT_SOURCE_DIR}
          -DOUT=${web_out} -DSTAMP=${web_stamp} -P ${CMAKE_CURRENT_SOURCE_DIR}/build_dashboard.cmake
  DEPENDS ${web_sources} ${CMAKE_CURRENT_SOURCE_DIR}/index.html ${CMAKE_CURRENT_SOURCE_DIR}/vite.config.mjs
          ${CMAKE_CURRENT_SOURCE_DIR}/package-lock.json ${CMAKE_CURRENT_SOURCE_DIR}/build_dashboard.cmake
  COMMENT "Bundling the dashboard (Vite)" VERBATIM)
add_custom_target(cellvisor_web ALL DEPENDS ${web_stamp})
install(DIRECTORY ${web_out}/ DESTINATION ${CELLVISOR_WEB_INSTALL_DIR})
