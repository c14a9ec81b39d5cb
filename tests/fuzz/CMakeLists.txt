# Fuzz targets for every parser of outside input. Each target defines LLVMFuzzerTestOneInput.
# - WIKAF_FUZZ=ON (clang): real libFuzzer fuzzers under AddressSanitizer and UBSan (scripts/fuzz.sh).
# - otherwise: the same targets linked with a driver that replays the seed corpus, as CTest tests.
set(WIKAF_FUZZ_TARGETS epoch_json scenario_json getsensordata calibration_json query_params rule_upload session_state)
foreach(t ${WIKAF_FUZZ_TARGETS})
  if(WIKAF_FUZZ)
    add_executable(fuzz_${t} fuzz_${t}.cpp)
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(fuzz_${t} fuzz_${t}.cpp corpus_driver.cpp)
    add_test(NAME fuzz_corpus_${t} COMMAND fuzz_${t} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t})
  endif()
endforeach()
# Each target links the narrowest library that holds its parser: the fuzz build (clang, ASan) then
# compiles only what is fuzzed, not the command line, the importer's tools or the WebSocket client.
target_link_libraries(fuzz_epoch_json PRIVATE wikaf_codec)
target_link_libraries(fuzz_calibration_json PRIVATE wikaf_codec)
target_link_libraries(fuzz_scenario_json PRIVATE wikaf_codec_sim)
target_link_libraries(fuzz_getsensordata PRIVATE wikaf_import)
target_link_libraries(fuzz_query_params PRIVATE wikaf_api)
target_link_libraries(fuzz_rule_upload PRIVATE wikaf_service_app wikaf_codec)
target_link_libraries(fuzz_session_state PRIVATE wikaf_engine)
