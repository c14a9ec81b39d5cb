# The knowledge base's tests: scenario files of every rule file run through the real ClipsPrefilter,
# load errors, concurrency, the time-gap escape. Built only with the CLIPS prefilter.
if(NOT TARGET wikaf_clips)
  return()
endif()
find_package(nlohmann_json 3 REQUIRED)

file(GLOB WIKAF_CLIPS_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
# The scenario runner (wikaf_rules_check) and the side-by-side replay (wikaf_sim) of `wikaf rules
# check`, without the rest of the server.
add_executable(wikaf_clips_tests ${WIKAF_CLIPS_TEST_SOURCES})
target_link_libraries(wikaf_clips_tests PRIVATE wikaf_rules_check wikaf_sim wikaf_clips nlohmann_json::nlohmann_json
                                                GTest::gtest_main)
target_compile_definitions(wikaf_clips_tests PRIVATE WIKAF_HAVE_CLIPS=1
                           WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}")
gtest_discover_tests(wikaf_clips_tests DISCOVERY_TIMEOUT 60)

# Benchmark (not a test): median and p99 microseconds per full epoch.
add_executable(wikaf_bench_prefilter bench_prefilter.cpp)
target_link_libraries(wikaf_bench_prefilter PRIVATE wikaf_clips)
target_compile_definitions(wikaf_bench_prefilter PRIVATE WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}")
set_target_properties(wikaf_bench_prefilter PROPERTIES EXCLUDE_FROM_ALL TRUE)  # built by scripts/bench.sh
target_compile_options(wikaf_bench_prefilter PRIVATE $<$<CONFIG:RelWithDebInfo>:-O2>)  # not the tests' -O1

# Not a test: every epoch's fingerprint (verdicts, sigmas, flags, reasons in order) of simulated
# sessions under three profiles, for a byte-for-byte comparison of two rule bases or two builds.
add_executable(wikaf_dump_fingerprints dump_fingerprints.cpp)
target_link_libraries(wikaf_dump_fingerprints PRIVATE wikaf_rules_check wikaf_clips nlohmann_json::nlohmann_json)
target_compile_definitions(wikaf_dump_fingerprints PRIVATE WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}")
