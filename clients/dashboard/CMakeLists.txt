# The operator dashboard: plain ES modules (src/) and Leaflet from npm (package-lock.json),
# assembled by build.mjs into server/dashboard/ next to the wikaf binary, where `wikaf serve` finds
# it, and installed to share/wikaf/dashboard. Built in the default build when node and npm are
# there (scripts/setup.sh installs them and runs npm ci); never fetched at run time.
find_program(WIKAF_NODE_EXECUTABLE node)
find_program(WIKAF_NPM_EXECUTABLE npm)
if(NOT WIKAF_NODE_EXECUTABLE OR NOT WIKAF_NPM_EXECUTABLE)
  message(STATUS "dashboard: node or npm not found; the dashboard is not built")
  return()
endif()
set(WIKAF_DASHBOARD_OUTPUT_DIR ${CMAKE_BINARY_DIR}/server/dashboard CACHE INTERNAL "the built dashboard")
file(GLOB WIKAF_DASHBOARD_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*)
set(node_modules_stamp ${CMAKE_CURRENT_SOURCE_DIR}/node_modules/.package-lock.json)
# npm ci only when node_modules is missing or older than the lock file (setup.sh runs it first).
add_custom_command(
  OUTPUT ${node_modules_stamp}
  COMMAND ${WIKAF_NPM_EXECUTABLE} ci --no-audit --no-fund --loglevel=error
  WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/package.json ${CMAKE_CURRENT_SOURCE_DIR}/package-lock.json
  COMMENT "dashboard: npm ci")
add_custom_command(
  OUTPUT ${WIKAF_DASHBOARD_OUTPUT_DIR}/BUILD.txt
  COMMAND ${WIKAF_NODE_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/build.mjs ${WIKAF_DASHBOARD_OUTPUT_DIR}
  DEPENDS ${WIKAF_DASHBOARD_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/build.mjs ${node_modules_stamp}
  COMMENT "dashboard: assembling into ${WIKAF_DASHBOARD_OUTPUT_DIR}")
add_custom_target(wikaf_dashboard ALL DEPENDS ${WIKAF_DASHBOARD_OUTPUT_DIR}/BUILD.txt)
install(DIRECTORY ${WIKAF_DASHBOARD_OUTPUT_DIR}/ DESTINATION share/wikaf/dashboard)
