# The cluster's real components, started the way a user starts them (scripts/pg_local.sh,
# scripts/cluster.sh: PostgreSQL, 3 nodes, HAProxy with deploy/haproxy.cfg) on 127.0.0.1. CTest
# label cluster; together within 5 minutes on a loaded 2-core machine (ctest -L cluster).
add_test(NAME cluster.pg_local COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_pg_local.sh
                                       ${PROJECT_SOURCE_DIR}/scripts/pg_local.sh)
set_tests_properties(cluster.pg_local PROPERTIES TIMEOUT 180 LABELS cluster)

# The cluster client and checker (cluster_client.cpp): streams sessions through HAProxy, then checks.
find_package(nlohmann_json REQUIRED)
add_executable(wikaf_cluster_client cluster_client.cpp)
target_link_libraries(wikaf_cluster_client PRIVATE wikaf_transport wikaf_ws_client nlohmann_json::nlohmann_json)
add_dependencies(wikaf_cluster_client wikaf)

# Routing: the same session id reaches the same node over REST and WebSocket; the nodes see the
# client's address (PROXY v2); a killed node's sessions move and come back with it; TLS at HAProxy.
add_test(NAME cluster.routing COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_routing.sh ${PROJECT_SOURCE_DIR}
                                      ${PROJECT_BINARY_DIR})
set_tests_properties(cluster.routing PROPERTIES TIMEOUT 150 LABELS cluster RESOURCE_LOCK cluster)

# 3 nodes: 300 sessions, HTTP and WebSocket, about 60 s through HAProxy, then the checker; and the
# same with failover: one node SIGKILLed mid-walk, later another SIGSTOPped past its lease and
# SIGCONTed; then the checker (every acknowledged epoch stored once, no seq acknowledged twice,
# estimates and smoothed tracks equal a single node's, sessions that moved continued).
add_test(NAME cluster.fault_free COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_stream.sh fault_free 3
                                         ${PROJECT_SOURCE_DIR} $<TARGET_FILE:wikaf_cluster_client>)
set_tests_properties(cluster.fault_free PROPERTIES TIMEOUT 240 LABELS cluster RESOURCE_LOCK cluster)
add_test(NAME cluster.failover COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_stream.sh failover 3
                                       ${PROJECT_SOURCE_DIR} $<TARGET_FILE:wikaf_cluster_client>)
set_tests_properties(cluster.failover PROPERTIES TIMEOUT 240 LABELS cluster RESOURCE_LOCK cluster)
