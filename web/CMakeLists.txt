# The operator dashboard: static files that cellvisord serves on its --http port. They talk to
# the supervisor only through the public API (JSON-RPC over the WebSocket at /api).
set(CELLVISOR_WEB_FILES index.html app.js style.css)
set(outputs)
foreach(f IN LISTS CELLVISOR_WEB_FILES)
  set(out ${CMAKE_BINARY_DIR}/${CELLVISOR_WEB_INSTALL_DIR}/${f})
  add_custom_command(OUTPUT ${out}
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${CMAKE_CURRENT_SOURCE_DIR}/${f} ${out}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${f} VERBATIM)
  list(APPEND outputs ${out})
  install(FILES ${f} DESTINATION ${CELLVISOR_WEB_INSTALL_DIR})
endforeach()
add_custom_target(cellvisor_web ALL DEPENDS ${outputs})
