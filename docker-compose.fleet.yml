# The main stack as a fleet's hub (docs/fleet.md): on top of docker-compose.yml, the shared services (the
# sorter, motion, the recorder) serve every cell of the fleet file, each with its cell config, and the
# fleet API (GET /cells, POST /sort, ...) runs on SONRT_FLEET_API_PORT. The first cell of the file is the
# main stack's own (SONRT_CELL); each other cell is a project of docker-compose.cell.yml.
#   COMPOSE_PROJECT_NAME=sonrt SONRT_FLEET_FILE=$PWD/fleet.yaml \
#     docker compose -f docker-compose.yml -f docker-compose.fleet.yml up -d
# The access control must cover every cell: `sonrt secure init --fleet fleet.yaml` (SONRT_SECURE_DIR).
# A cell_config in the fleet file is a path inside the containers (a file of the image, e.g.
# /app/tests/data/three_rows.yaml, or one mounted here).
x-fleet: &fleet
  SONRT_FLEET_CONFIG: /fleet/fleet.yaml

services:
  sorter:
    environment:
      <<: *fleet
    volumes:
      - ${SONRT_FLEET_FILE:?set SONRT_FLEET_FILE to the fleet file on this host}:/fleet/fleet.yaml:ro

  motion:
    environment:
      <<: *fleet
    volumes:
      - ${SONRT_FLEET_FILE:?set SONRT_FLEET_FILE to the fleet file on this host}:/fleet/fleet.yaml:ro

  recorder:
    environment:
      <<: *fleet
    volumes:
      - ${SONRT_FLEET_FILE:?set SONRT_FLEET_FILE to the fleet file on this host}:/fleet/fleet.yaml:ro

  fleet:
    image: sonrt:0.1.0
    restart: unless-stopped
    command: ["run", "fleet"]
    environment:
      <<: *fleet
      SONRT_ZENOH_CONFIG: /secure/fleet.json5 # SONRT_ZENOH_CONNECT is the image's (Dockerfile)
      SONRT_ZENOH_LEASE_MS: ${SONRT_ZENOH_LEASE_MS:-3000}
      SONRT_LOG_LEVEL: ${SONRT_LOG_LEVEL:-INFO}
      SONRT_FLEET_API_HOST: 0.0.0.0
      SONRT_FLEET_API_PORT: "8070"
      SONRT_API_TOKEN: # this host's operator token (scripts/docker-up.sh exports it), as the executives'
      SONRT_API_VIEWER_TOKEN:
    ports:
      - "${SONRT_FLEET_API_PORT:-8070}:8070"
    volumes:
      - ${SONRT_FLEET_FILE:?set SONRT_FLEET_FILE to the fleet file on this host}:/fleet/fleet.yaml:ro
      - secure:/secure:ro
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      interval: 10s
      timeout: 15s
      retries: 5
      start_period: 20s
      test:
        - CMD
        - python
        - -c
        - "import json, sys, urllib.request; sys.exit(0 if json.load(urllib.request.urlopen('http://127.0.0.1:8070/health', timeout=5))['ok'] else 1)"
