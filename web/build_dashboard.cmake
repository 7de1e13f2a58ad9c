# cmake -DNODE=... -DWEB_DIR=... -DOUT=... -DSTAMP=... -P build_dashboard.cmake
# Runs Vite from web/node_modules; where Node.js or the npm packages are missing it writes a page
# that says so instead, and leaves no stamp, so the next build tries again.
set(vite ${WEB_DIR}/node_modules/vite/bin/vite.js)
set(why "")
if(NOT NODE)
  set(why "Node.js was not found when cellvisor was built")
elseif(NOT EXISTS ${vite} OR NOT EXISTS ${WEB_DIR}/node_modules/three OR NOT EXISTS ${WEB_DIR}/node_modules/@dagrejs/dagre)
  set(why "web/node_modules is missing (npm ci in web/ had not run)")
endif()
if(why STREQUAL "")
  execute_process(COMMAND ${CMAKE_COMMAND} -E env CELLVISOR_WEB_OUT=${OUT} ${NODE} ${vite} build
                  WORKING_DIRECTORY ${WEB_DIR} RESULT_VARIABLE rc)
  if(rc EQUAL 0)
    file(TOUCH ${STAMP})
    return()
  endif()
  set(why "the Vite build failed (exit ${rc})")
endif()
file(REMOVE ${STAMP})
message(WARNING "dashboard not built: ${why}; run scripts/setup.sh (it installs nodejs and npm and runs npm ci in web/)")
file(MAKE_DIRECTORY ${OUT})
file(WRITE ${OUT}/index.html "<!doctype html>
<html lang=\"en\"><head><meta charset=\"utf-8\"><title>cellvisor</title></head>
<body><h1>cellvisor</h1><p>The dashboard was not built: ${why}. Run scripts/setup.sh and build again.
The control API on this port (WebSocket /api) works without it.</p></body></html>
")
