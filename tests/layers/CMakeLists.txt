# The layer table of docs/architecture.md against every #include of the tree.
add_executable(wikaf_layers_tests test_layers.cpp layer_rules.cpp)
target_link_libraries(wikaf_layers_tests PRIVATE GTest::gtest_main)
target_compile_definitions(wikaf_layers_tests PRIVATE WIKAF_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(wikaf_layers_tests DISCOVERY_TIMEOUT 60)
