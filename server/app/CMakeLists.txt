# The service's application layer.
# wikaf_rules_check: loads a knowledge base and runs its scenario tests (`wikaf rules check`, and
# the check of every uploaded rule base); the engine and the CLIPS bridge alone.
if(TARGET wikaf_clips)
  add_library(wikaf_rules_check STATIC rules_check.cpp)
  target_link_libraries(wikaf_rules_check PUBLIC wikaf_clips wikaf_engine nlohmann_json::nlohmann_json)
  target_compile_definitions(wikaf_rules_check PUBLIC WIKAF_HAVE_CLIPS=1)
endif()
# wikaf_service_app: the session manager (one session per walker, replay after a restart), rule
# bases and their swap, keys and hashing, the prefilter by name, the retention of old sessions.
# Hashing, randomness and the constant-time comparison come from OpenSSL's libcrypto (crypto.cpp).
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
add_library(wikaf_service_app STATIC session_manager.cpp stored_epoch_reader.cpp smoothed_encoder.cpp session_ownership.cpp cluster_bus.cpp rule_bases.cpp keys.cpp crypto.cpp prefilters.cpp
                                     retention.cpp)
target_link_libraries(wikaf_service_app PUBLIC wikaf_codec wikaf_store wikaf_config wikaf_obs wikaf_engine
                                               nlohmann_json::nlohmann_json PRIVATE OpenSSL::Crypto)
if(TARGET wikaf_clips)
  target_link_libraries(wikaf_service_app PUBLIC wikaf_rules_check wikaf_clips)
  target_compile_definitions(wikaf_service_app PUBLIC WIKAF_HAVE_CLIPS=1)
endif()
target_compile_definitions(wikaf_service_app PRIVATE WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}")
