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
  target_link_libraries(fuzz_${t} PRIVATE wikaf_cli)
endforeach()
target_link_libraries(fuzz_getsensordata PRIVATE wikaf_import)
