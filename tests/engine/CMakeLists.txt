file(GLOB WIKAF_ENGINE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM WIKAF_ENGINE_TEST_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/test_session_state.cpp)
add_executable(wikaf_engine_tests ${WIKAF_ENGINE_TEST_SOURCES})
target_link_libraries(wikaf_engine_tests PRIVATE wikaf_engine wikaf_sim GTest::gtest_main)
gtest_discover_tests(wikaf_engine_tests DISCOVERY_TIMEOUT 60)

# Checkpoints (engine/session_state): resumed sessions against uninterrupted runs, over the shared
# vienna-tg2 scenario and IPIN 2023 dev walks (read by path), with the knowledge base.
if(TARGET wikaf_clips)
  add_executable(wikaf_session_state_tests test_session_state.cpp)
  target_link_libraries(wikaf_session_state_tests PRIVATE wikaf_engine wikaf_sim wikaf_codec_sim wikaf_import wikaf_clips
                                                          GTest::gtest_main)
  target_compile_definitions(wikaf_session_state_tests PRIVATE WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}"
                             WIKAF_SHARED_DATA_DIR="${PROJECT_SOURCE_DIR}/../shared/data")
  gtest_discover_tests(wikaf_session_state_tests DISCOVERY_TIMEOUT 60)
endif()
