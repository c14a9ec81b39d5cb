# docker compose -f docker/compose.yaml up --build
# The first start prints the bootstrap admin key once in the log (docker compose logs wikaf),
# unless WIKAF_ADMIN_KEY is set (e.g. in an .env file next to this one).
services:
  wikaf:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "8080:8080"
    environment:
      WIKAF_DB: /var/lib/wikaf/wikaf.db
      WIKAF_LISTEN: 0.0.0.0:8080
      WIKAF_ADMIN_KEY: ${WIKAF_ADMIN_KEY:-}
    volumes:
      - wikaf-data:/var/lib/wikaf
    restart: unless-stopped
volumes:
  wikaf-data:
