# Browser end-to-end tests of the web app (docs/web.md): `npm test` in this
# folder against the build's station-server and pi-agent. Needs node/npm,
# Debian's chromium and `npm install` here (scripts/install-deps does it);
# when one is missing the test fails and says which, it is never skipped.
# Included from tests/CMakeLists.txt with `add_subdirectory(e2e)`.
find_program(STATION_NPM npm)
if(NOT STATION_NPM)
  set(STATION_NPM npm)
endif()
add_test(NAME web_e2e_test COMMAND ${STATION_NPM} test --silent
  WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR})
set_tests_properties(web_e2e_test PROPERTIES
  ENVIRONMENT "STATION_BINARY_DIR=${PROJECT_BINARY_DIR}/bin"
  TIMEOUT 600
  RUN_SERIAL TRUE
  LABELS "e2e;web")
