# wikaf_transport: the HTTP server and client (the only cpp-httplib user; Debian builds it as a
# shared library with these feature macros).
find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
pkg_check_modules(CPP_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
add_library(wikaf_transport STATIC http_server.cpp)
target_include_directories(wikaf_transport PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(wikaf_transport PUBLIC Threads::Threads PRIVATE PkgConfig::CPP_HTTPLIB)
