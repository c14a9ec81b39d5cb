# The soak load client (scripts/soak.sh): not registered with CTest. Uses Beast directly.
find_package(Boost 1.74 REQUIRED COMPONENTS system)
find_package(Threads REQUIRED)
add_executable(wikaf_soak_client soak_client.cpp)
target_link_libraries(wikaf_soak_client PRIVATE wikaf_cli Boost::system Threads::Threads)
add_dependencies(wikaf_soak_client wikaf)
