# wikaf_obs: structured logs (one JSON line each), metrics, the latency histogram, the wall clock.
find_package(Threads REQUIRED)
add_library(wikaf_obs STATIC clock.cpp log.cpp metrics.cpp)
target_include_directories(wikaf_obs PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(wikaf_obs PUBLIC Threads::Threads PRIVATE nlohmann_json::nlohmann_json)
