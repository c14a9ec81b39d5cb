# A WiKaF cluster in containers: PostgreSQL 15, three nodes and HAProxy 2.6 in front, with the same
# HAProxy configuration as scripts/cluster.sh and the cluster tests (deploy/haproxy.cfg, mounted
# read-only; only its environment differs). See docs/scaling.md.
#
# UNTESTED: no Docker engine runs where this project is developed and tested. It is kept
# consistent with scripts/cluster.sh by construction (the same deploy/haproxy.cfg, the same
# settings), not by a run.
#
#   WIKAF_PG_PASSWORD=... WIKAF_ADMIN_KEY=wk_... WIKAF_TLS_PEM=/path/cert-and-key.pem \
#     docker compose -f docker/compose.cluster.yaml up --build
#
# HAProxy listens on 443 (TLS with WIKAF_TLS_PEM: the certificate chain and its key in one PEM
# file). The nodes are reachable only on the compose network; they expect HAProxy's PROXY v2
# header, so HAProxy has a fixed address there (172.28.0.10) that they name.
x-node: &node
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment: &node-env
    WIKAF_DB: postgresql://wikaf:${WIKAF_PG_PASSWORD:?set WIKAF_PG_PASSWORD}@postgres:5432/wikaf
    WIKAF_LISTEN: 0.0.0.0:8080
    WIKAF_PROXY_PROTOCOL_FROM: 172.28.0.10
    WIKAF_ADMIN_KEY: ${WIKAF_ADMIN_KEY:?set WIKAF_ADMIN_KEY}
  depends_on:
    postgres:
      condition: service_healthy
  restart: unless-stopped
  networks: [wikaf]

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: wikaf
      POSTGRES_PASSWORD: ${WIKAF_PG_PASSWORD:?set WIKAF_PG_PASSWORD}
      POSTGRES_DB: wikaf
    volumes:
      - wikaf-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "wikaf", "-d", "wikaf"]
      interval: 2s
      timeout: 3s
      retries: 30
    restart: unless-stopped
    networks: [wikaf]

  node1:
    <<: *node
    environment:
      <<: *node-env
      WIKAF_NODE_ID: node1
  node2:
    <<: *node
    environment:
      <<: *node-env
      WIKAF_NODE_ID: node2
    depends_on: [node1]  # node1 applies the migrations first
  node3:
    <<: *node
    environment:
      <<: *node-env
      WIKAF_NODE_ID: node3
    depends_on: [node1]

  haproxy:
    image: haproxy:2.6
    command: ["haproxy", "-db", "-f", "/usr/local/etc/haproxy/haproxy.cfg"]
    environment:
      WIKAF_HAPROXY_HTTPS: ":443"
      WIKAF_HAPROXY_CERT: /usr/local/etc/haproxy/tls.pem
      WIKAF_NODE1: node1:8080
      WIKAF_NODE2: node2:8080
      WIKAF_NODE3: node3:8080
    volumes:
      - ../deploy/haproxy.cfg:/usr/local/etc/haproxy/haproxy.cfg:ro
      - ${WIKAF_TLS_PEM:?set WIKAF_TLS_PEM}:/usr/local/etc/haproxy/tls.pem:ro
    # The image runs HAProxy as user haproxy: allowed to bind 443 (and WIKAF_TLS_PEM must be
    # readable by it).
    sysctls:
      net.ipv4.ip_unprivileged_port_start: 0
    ports:
      - "443:443"
    depends_on: [node1, node2, node3]
    restart: unless-stopped
    networks:
      wikaf:
        ipv4_address: 172.28.0.10

networks:
  wikaf:
    ipam:
      config:
        - subnet: 172.28.0.0/24

volumes:
  wikaf-pg:
