file(GLOB WIKAF_ENGINE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(wikaf_engine_tests ${WIKAF_ENGINE_TEST_SOURCES})
target_link_libraries(wikaf_engine_tests PRIVATE wikaf_engine wikaf_sim GTest::gtest_main)
gtest_discover_tests(wikaf_engine_tests DISCOVERY_TIMEOUT 60)
