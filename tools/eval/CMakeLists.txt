# wikaf_log_eval: recorded GetSensorData walks through the in-process engine, scored (`wikaf eval LOG`).
add_library(wikaf_log_eval STATIC log_eval.cpp)
target_link_libraries(wikaf_log_eval PUBLIC wikaf_engine wikaf_import)
