# Benchmarks: separate executables that print figures; not registered with CTest.
# scripts/bench.sh builds them in Release and prints one table.
add_executable(wikaf_bench_engine bench_engine.cpp)
target_link_libraries(wikaf_bench_engine PRIVATE wikaf_engine wikaf_sim)
if(TARGET wikaf_clips)
  target_link_libraries(wikaf_bench_engine PRIVATE wikaf_clips)
  target_compile_definitions(wikaf_bench_engine PRIVATE WIKAF_HAVE_CLIPS=1
                             WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}")
endif()

# The service benchmarks use cpp-httplib and Beast directly (allowed in tests and benchmarks).
find_package(PkgConfig REQUIRED)
pkg_check_modules(WIKAF_BENCH_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
find_package(Boost 1.74 REQUIRED COMPONENTS system)
find_package(Threads REQUIRED)

# A bare cpp-httplib echo server with the service's thread pool: the ceiling of the HTTP layer.
add_executable(wikaf_bench_echo_server bench_echo_server.cpp)
target_link_libraries(wikaf_bench_echo_server PRIVATE PkgConfig::WIKAF_BENCH_HTTPLIB Threads::Threads)

# The load client: HTTP batches, WebSocket sessions, storage, start-up, against `wikaf serve`.
add_executable(wikaf_bench_service bench_service.cpp)
find_package(OpenSSL REQUIRED)
target_link_libraries(wikaf_bench_service PRIVATE wikaf_cli PkgConfig::WIKAF_BENCH_HTTPLIB Boost::system OpenSSL::SSL
                                          OpenSSL::Crypto Threads::Threads)
target_compile_definitions(wikaf_bench_service PRIVATE WIKAF_BINARY="$<TARGET_FILE:wikaf>"
                           WIKAF_ECHO_BINARY="$<TARGET_FILE:wikaf_bench_echo_server>")
add_dependencies(wikaf_bench_service wikaf wikaf_bench_echo_server)

# Storage alone: estimates per second committed through Storage::write.
add_executable(wikaf_bench_storage bench_storage.cpp)
target_link_libraries(wikaf_bench_storage PRIVATE wikaf_cli Threads::Threads)
if(TARGET wikaf_clips)
  target_compile_definitions(wikaf_bench_storage PRIVATE WIKAF_HAVE_CLIPS=1
                             WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}")
endif()

# The wire codec alone: decoding epoch batches, writing estimates.
add_executable(wikaf_bench_codec bench_codec.cpp)
target_link_libraries(wikaf_bench_codec PRIVATE wikaf_cli)

# The front door (issue 18): attackers' connections and a fleet of keep-alive clients against `wikaf serve`.
add_executable(wikaf_bench_edge bench_edge.cpp)
target_link_libraries(wikaf_bench_edge PRIVATE wikaf_cli PkgConfig::WIKAF_BENCH_HTTPLIB Boost::system Threads::Threads)
target_compile_definitions(wikaf_bench_edge PRIVATE WIKAF_BINARY="$<TARGET_FILE:wikaf>")
add_dependencies(wikaf_bench_edge wikaf)

# The stored texts' compression dictionaries (schema/dictionaries/): trained on simulated walks.
if(TARGET wikaf_clips)
  add_executable(wikaf_make_dictionaries make_dictionaries.cpp)
  pkg_check_modules(WIKAF_BENCH_ZSTD REQUIRED IMPORTED_TARGET libzstd)
  target_link_libraries(wikaf_make_dictionaries PRIVATE wikaf_cli PkgConfig::WIKAF_BENCH_ZSTD)
  target_compile_definitions(wikaf_make_dictionaries PRIVATE WIKAF_SOURCE_RULES_DIR="${WIKAF_SOURCE_RULES_DIR}")
endif()

# A cluster's failover time (issue 19): sessions of one node streaming through HAProxy when it is
# killed or paused; started by scripts/bench.sh's cluster section against scripts/cluster.sh.
find_package(nlohmann_json REQUIRED)
add_executable(wikaf_bench_failover bench_failover.cpp)
target_link_libraries(wikaf_bench_failover PRIVATE wikaf_transport nlohmann_json::nlohmann_json Threads::Threads)
