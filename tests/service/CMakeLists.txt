file(GLOB WIKAF_SERVICE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(wikaf_service_tests ${WIKAF_SERVICE_TEST_SOURCES})
target_link_libraries(wikaf_service_tests PRIVATE wikaf_cli GTest::gtest_main)
target_compile_definitions(wikaf_service_tests PRIVATE
  WIKAF_BINARY="$<TARGET_FILE:wikaf>"
  WIKAF_OPENAPI_SPEC="${PROJECT_SOURCE_DIR}/schema/openapi.yaml"
  WIKAF_MESSAGE_SCHEMAS="${PROJECT_SOURCE_DIR}/schema/messages.schema.json"
  WIKAF_MIGRATIONS_DIR="${PROJECT_SOURCE_DIR}/schema/migrations"
  WIKAF_SERVER_SOURCE_DIR="${PROJECT_SOURCE_DIR}/server"
  WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}")
add_dependencies(wikaf_service_tests wikaf)
gtest_discover_tests(wikaf_service_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)
