file(GLOB WIKAF_SERVER_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(wikaf_server_tests ${WIKAF_SERVER_TEST_SOURCES})
target_link_libraries(wikaf_server_tests PRIVATE wikaf_cli GTest::gtest_main)
gtest_discover_tests(wikaf_server_tests DISCOVERY_TIMEOUT 60)
