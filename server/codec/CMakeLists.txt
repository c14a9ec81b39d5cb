# wikaf_codec: JSON of the wire format (epochs, estimates, WebSocket messages) and of
# the API's own messages (sessions, problems, track pages and exports, keys, buildings, rule bases).
add_library(wikaf_codec STATIC json_codec.cpp api_json.cpp)
target_link_libraries(wikaf_codec PUBLIC wikaf_engine wikaf_store wikaf_obs PRIVATE nlohmann_json::nlohmann_json)
# wikaf_codec_sim: JSON of the simulator's scenario and truth files (the command line's, not the service's).
add_library(wikaf_codec_sim STATIC scenario_json.cpp)
target_link_libraries(wikaf_codec_sim PUBLIC wikaf_codec wikaf_sim PRIVATE nlohmann_json::nlohmann_json)
