# Benchmarks: separate executables that print figures; not registered with CTest.
add_executable(wikaf_bench_engine bench_engine.cpp)
target_link_libraries(wikaf_bench_engine PRIVATE wikaf_engine)
