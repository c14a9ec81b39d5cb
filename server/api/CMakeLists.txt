# wikaf_api: the REST handlers (over wikaf_transport), the WebSocket front end (the only
# Boost.Beast/Asio user), the dashboard's static mount, and Service, which wires them.
find_package(Boost 1.74 REQUIRED COMPONENTS system)
add_library(wikaf_api STATIC access_policy.cpp rest_api.cpp ws_server.cpp dashboard.cpp service.cpp)
target_link_libraries(wikaf_api PUBLIC wikaf_service_app wikaf_transport wikaf_codec wikaf_store wikaf_config wikaf_obs
                                PRIVATE Boost::system)
target_compile_definitions(wikaf_api PRIVATE WIKAF_VERSION="${PROJECT_VERSION}")
