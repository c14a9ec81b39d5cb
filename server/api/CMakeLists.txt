# wikaf_api: the REST handlers and the WebSocket protocol (both over wikaf_transport), the
# dashboard's static mount, and Service, which wires them.
add_library(wikaf_api STATIC access_policy.cpp rest_api.cpp ws_server.cpp live_relay.cpp dashboard.cpp service.cpp)
target_link_libraries(wikaf_api PUBLIC wikaf_service_app wikaf_transport wikaf_codec wikaf_store wikaf_config wikaf_obs)
target_compile_definitions(wikaf_api PRIVATE WIKAF_VERSION="${PROJECT_VERSION}")
