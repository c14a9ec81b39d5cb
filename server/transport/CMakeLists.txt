# wikaf_transport: the HTTP/WebSocket server on Boost.Beast/Asio with TLS from OpenSSL on the socket
# (http_server.cpp, tls_stream.cpp), the HTTP client
# on cpp-httplib (http_client.cpp; Debian builds it as a shared library with these feature macros),
# the PROXY v2 parser and the static files.
find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
find_package(Boost 1.74 REQUIRED COMPONENTS system)
find_package(OpenSSL REQUIRED)
pkg_check_modules(CPP_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
add_library(wikaf_transport STATIC http_server.cpp http_types.cpp http_client.cpp proxy_protocol.cpp static_files.cpp
                                   tls_stream.cpp)
target_include_directories(wikaf_transport PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(wikaf_transport PUBLIC Threads::Threads
                                      PRIVATE PkgConfig::CPP_HTTPLIB Boost::system OpenSSL::SSL OpenSSL::Crypto)
# wikaf_ws_client: the blocking WebSocket client (`wikaf replay --ws`, the tests, the cluster's load
# client), its own target so that the service's layers and the fuzz build do not compile it.
add_library(wikaf_ws_client STATIC ws_client.cpp)
target_include_directories(wikaf_ws_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(wikaf_ws_client PUBLIC Threads::Threads PRIVATE Boost::system OpenSSL::SSL OpenSSL::Crypto)
