# One more cell of a fleet (docs/fleet.md): its own services (the arm, perception, the executive) as a
# compose project of its own, on the router and the bus credentials of the fleet's main stack (a project
# of docker-compose.yml + docker-compose.fleet.yml, named SONRT_FLEET_PROJECT, default `sonrt`):
#   SONRT_CELL=cell2 SONRT_API_PORT=8081 docker compose -p sonrt-cell2 -f docker-compose.cell.yml up -d
# The cell must be in the fleet file the main stack's shared services were started with. Its executive's
# job history and calibration live in this project's volumes; its recordings in the main stack's recorder.
x-cell-service: &cell-service
  image: sonrt:0.1.0
  restart: unless-stopped
  environment: &cell-environment # SONRT_ZENOH_CONNECT is the image's (Dockerfile)
    SONRT_CELL: "${SONRT_CELL:?set SONRT_CELL to this cell's id in the fleet file}"
    SONRT_LOG_LEVEL: ${SONRT_LOG_LEVEL:-INFO}
    SONRT_ZENOH_LEASE_MS: ${SONRT_ZENOH_LEASE_MS:-3000}
    SONRT_CALIBRATION: /data/calibration/calibration.json
    SONRT_CELL_CONFIG: ${SONRT_CELL_CONFIG_IN_IMAGE:-} # a cell config of the image; empty: the packaged one

x-liveliness-check: &liveliness-check
  interval: 10s
  timeout: 15s
  retries: 5
  start_period: 20s

services:
  sim_arm:
    <<: *cell-service
    command: ["run", "sim_arm"]
    environment:
      <<: *cell-environment
      SONRT_ZENOH_CONFIG: /secure/sim_arm.json5
      SONRT_SIM_REALTIME: ${SONRT_SIM_REALTIME:-0}
    volumes:
      - secure:/secure:ro
    healthcheck:
      <<: *liveliness-check
      test: ["CMD", "python", "-m", "sonrt_tools.health", "arm", "camera", "sim"]

  perception:
    <<: *cell-service
    command: ["run", "perception"]
    environment:
      <<: *cell-environment
      SONRT_ZENOH_CONFIG: /secure/perception.json5
    volumes:
      - calibration:/data/calibration:ro
      - secure:/secure:ro
    healthcheck:
      <<: *liveliness-check
      test: ["CMD", "python", "-m", "sonrt_tools.health", "perception"]

  executive:
    <<: *cell-service
    command: ["run", "executive"]
    environment:
      <<: *cell-environment
      SONRT_ZENOH_CONFIG: /secure/executive.json5
      SONRT_API_HOST: 0.0.0.0
      SONRT_API_PORT: "8080"
      SONRT_EXECUTIVE_DB: /data/executive/jobs.sqlite3
      SONRT_API_TOKEN: # the fleet's operator token (export it on this host, as scripts/docker-up.sh does)
      SONRT_API_VIEWER_TOKEN:
      SONRT_API_TOKEN_HOME: /data/executive/api-token
    ports:
      - "${SONRT_API_PORT:?set SONRT_API_PORT to this cell's REST port on this host}:8080"
    volumes:
      - executive:/data/executive
      - calibration:/data/calibration
      - secure:/secure:ro
    healthcheck:
      <<: *liveliness-check
      test:
        - CMD
        - python
        - -c
        - "import json, sys, urllib.request; sys.exit(0 if json.load(urllib.request.urlopen('http://127.0.0.1:8080/health', timeout=5))['ok'] else 1)"

networks:
  default:
    name: ${SONRT_FLEET_PROJECT:-sonrt}_default # the main stack's network, where its router is
    external: true

volumes:
  secure: # the main stack's bus credentials (secure-setup wrote them there)
    name: ${SONRT_FLEET_PROJECT:-sonrt}_secure
    external: true
  executive: # this cell's job history
  calibration: # this cell's camera calibration
