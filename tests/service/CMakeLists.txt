file(GLOB WIKAF_SERVICE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM WIKAF_SERVICE_TEST_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/test_front_door.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/test_storage_backends.cpp ${CMAKE_CURRENT_SOURCE_DIR}/test_session_ownership.cpp)
add_executable(wikaf_service_tests ${WIKAF_SERVICE_TEST_SOURCES})
find_package(SQLite3 REQUIRED)  # test_text_compression writes a row as an older binary did
target_link_libraries(wikaf_service_tests PRIVATE wikaf_cli SQLite::SQLite3 GTest::gtest_main)
target_compile_definitions(wikaf_service_tests PRIVATE
  WIKAF_BINARY="$<TARGET_FILE:wikaf>"
  WIKAF_OPENAPI_SPEC="${PROJECT_SOURCE_DIR}/schema/openapi.yaml"
  WIKAF_MESSAGE_SCHEMAS="${PROJECT_SOURCE_DIR}/schema/messages.schema.json"
  WIKAF_MIGRATIONS_DIR="${PROJECT_SOURCE_DIR}/schema/migrations"
  WIKAF_SERVER_SOURCE_DIR="${PROJECT_SOURCE_DIR}/server"
  WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}")
add_dependencies(wikaf_service_tests wikaf)
gtest_discover_tests(wikaf_service_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)

# The front door (issue 18) as an attacker tries it: its own target, with OpenSSL for the TLS client.
find_package(OpenSSL REQUIRED COMPONENTS SSL Crypto)
add_executable(wikaf_front_door_tests test_front_door.cpp)
target_link_libraries(wikaf_front_door_tests PRIVATE wikaf_cli OpenSSL::SSL OpenSSL::Crypto GTest::gtest_main)
target_compile_definitions(wikaf_front_door_tests PRIVATE WIKAF_BINARY="$<TARGET_FILE:wikaf>"
  WIKAF_MESSAGE_SCHEMAS="${PROJECT_SOURCE_DIR}/schema/messages.schema.json")
add_dependencies(wikaf_front_door_tests wikaf)
gtest_discover_tests(wikaf_front_door_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)

# (less the ones that edit the SQLite file directly)
set(WIKAF_SERVICE_PG_FILTER "RestApiTest.*:EndToEnd.*:WebSocketTest.*:OrganisationsTest.*:PairingInProcess.*:AccessControlTest.*:-RestApiTest.ARowStoredWithoutAHashIsComparedByItsStoredText:RestApiTest.ReplaysPlayBackTheStoredDecisions")
# The storage interface against both backends (issue 19). The PostgreSQL cases use one private
# server per ctest run (fixture wikaf_pg: scripts/pg_local.sh into the build directory), a fresh
# database per test; its URL is in the file WIKAF_TEST_PG_URL_FILE names.
set(WIKAF_TEST_PG_DIR ${CMAKE_BINARY_DIR}/test-postgresql)
add_test(NAME storage.pg_start COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/pg_fixture.sh start ${WIKAF_TEST_PG_DIR}
                                       ${PROJECT_SOURCE_DIR}/scripts/pg_local.sh)
add_test(NAME storage.pg_stop COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/pg_fixture.sh stop ${WIKAF_TEST_PG_DIR}
                                      ${PROJECT_SOURCE_DIR}/scripts/pg_local.sh)
set_tests_properties(storage.pg_start PROPERTIES FIXTURES_SETUP wikaf_pg TIMEOUT 120)
set_tests_properties(storage.pg_stop PROPERTIES FIXTURES_CLEANUP wikaf_pg TIMEOUT 120)
add_executable(wikaf_storage_backend_tests test_storage_backends.cpp)
target_link_libraries(wikaf_storage_backend_tests PRIVATE wikaf_store GTest::gtest_main)
gtest_discover_tests(wikaf_storage_backend_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120
                     FIXTURES_REQUIRED wikaf_pg ENVIRONMENT WIKAF_TEST_PG_URL_FILE=${WIKAF_TEST_PG_DIR}/url)
# Session ownership in a cluster: two nodes in one process on the fixture's PostgreSQL.
add_executable(wikaf_ownership_tests test_session_ownership.cpp)
target_link_libraries(wikaf_ownership_tests PRIVATE wikaf_cli GTest::gtest_main)
target_compile_definitions(wikaf_ownership_tests PRIVATE WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}"
  WIKAF_BINARY="$<TARGET_FILE:wikaf>" WIKAF_MESSAGE_SCHEMAS="${PROJECT_SOURCE_DIR}/schema/messages.schema.json")
gtest_discover_tests(wikaf_ownership_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120
                     FIXTURES_REQUIRED wikaf_pg ENVIRONMENT WIKAF_TEST_PG_URL_FILE=${WIKAF_TEST_PG_DIR}/url)
# The service's REST, WebSocket and end-to-end tests once more on PostgreSQL (WIKAF_TEST_DB, test_config).
add_test(NAME service.on_postgresql COMMAND wikaf_service_tests --gtest_filter=${WIKAF_SERVICE_PG_FILTER})
set_tests_properties(service.on_postgresql PROPERTIES TIMEOUT 600 FIXTURES_REQUIRED wikaf_pg
  ENVIRONMENT "WIKAF_TEST_DB=postgresql;WIKAF_TEST_PG_URL_FILE=${WIKAF_TEST_PG_DIR}/url")
