# wikaf_config: the service's configuration: defaults, the JSON file, the environment, settings.
add_library(wikaf_config STATIC service_config.cpp config_file.cpp)
target_include_directories(wikaf_config PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(wikaf_config PRIVATE nlohmann_json::nlohmann_json)
