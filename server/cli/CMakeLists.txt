# wikaf_cli and the `wikaf` executable: the command line; main only wires. The binary is written to
# build/server/wikaf, where the dashboard (build/server/dashboard) sits beside it.
add_library(wikaf_cli STATIC cli.cpp cli_eval.cpp cli_eval_logs.cpp cli_keys.cpp cli_replay.cpp cli_rules.cpp
                             cli_score.cpp cli_serve.cpp cli_simulate.cpp files.cpp)
# Argument parsing and help texts: CLI11 (header-only).
find_package(CLI11 REQUIRED)
target_link_libraries(wikaf_cli PRIVATE CLI11::CLI11)
target_link_libraries(wikaf_cli PUBLIC wikaf_api wikaf_service_app wikaf_transport wikaf_ws_client wikaf_codec wikaf_codec_sim wikaf_sim wikaf_log_eval
                                       wikaf_import)
target_compile_definitions(wikaf_cli PRIVATE WIKAF_VERSION="${PROJECT_VERSION}"
                                             WIKAF_DEFAULT_SCENARIO="${PROJECT_SOURCE_DIR}/../shared/data/vienna-tg2/scenario.json")
add_executable(wikaf main.cpp)
target_link_libraries(wikaf PRIVATE wikaf_cli)
set_target_properties(wikaf PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/server)
install(TARGETS wikaf RUNTIME DESTINATION bin)
