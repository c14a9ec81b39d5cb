file(GLOB WIKAF_CLIENTS_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(wikaf_clients_tests ${WIKAF_CLIENTS_TEST_SOURCES})
target_link_libraries(wikaf_clients_tests PRIVATE wikaf_import GTest::gtest_main)
gtest_discover_tests(wikaf_clients_tests DISCOVERY_TIMEOUT 60)
