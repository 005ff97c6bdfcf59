# The whole cell: the cell's Zenoh router and one container per service, all from one image (Dockerfile).
#   scripts/docker-up.sh     builds the image (without a registry too), starts the stack, waits for healthy
#   docker compose up -d --wait     the same on a machine that has the image (or a registry) and compose v2
# then `sonrt sort` or curl -X POST localhost:8080/sort ... (docs/deployment.md).
# Services connect to tls/router:7447, each with its own credentials (docs/security.md). A service is healthy once its liveliness token is on the router
# (`sonrt health <name>`); the executive once its REST API answers /health. Every service waits for the router
# only: the services start side by side and find each other on the bus (the executive pauses a job while
# one it depends on is missing, and /health names it), so the stack is healthy within a health interval or
# two, not one interval per link of a start-order chain.
# docker-compose.eclipse-zenoh.yml swaps the router for eclipse/zenoh, where that image can be pulled.
# A fleet (docs/fleet.md): docker-compose.fleet.yml on top of this file makes the sorter, motion and the
# recorder serve every cell of a fleet file and adds the fleet API; docker-compose.cell.yml is one more
# cell's own services (arm, perception, executive), a compose project of its own on this router.
x-sonrt-service: &sonrt-service
  build:
    context: .
    args:
      BASE: ${SONRT_BASE_IMAGE:-python:3.11-slim-bookworm} # scripts/docker-build.sh: a base without a registry
  image: sonrt:0.1.0
  restart: unless-stopped
  # SONRT_ZENOH_CONNECT is the image's (Dockerfile): the router over TLS, its certificate signed by the
  # cell's own CA (/secure)
  environment: &sonrt-environment
    SONRT_CELL: ${SONRT_CELL:-cell1}
    SONRT_LOG_LEVEL: ${SONRT_LOG_LEVEL:-INFO}
    # how soon a silent link is dropped (a container cut off): the arm's watchdog and the job's pause act on it
    SONRT_ZENOH_LEASE_MS: ${SONRT_ZENOH_LEASE_MS:-3000}
    # the camera calibration: written by the executive, read at start by perception, motion and the
    # recorder (which follow every new one on the bus)
    SONRT_CALIBRATION: /data/calibration/calibration.json
  depends_on: &on-router
    router:
      condition: service_healthy

x-liveliness-check: &liveliness-check
  interval: 10s
  timeout: 15s
  retries: 5
  start_period: 20s

services:
  # The bus's credentials (sonrt secure init, on the host: scripts/docker-up.sh) copied into the `secure`
  # volume, owned by the services' user, owner-only. A setup step, not a service: docker-up.sh runs it
  # (`compose run --rm secure-setup`) before `up`; SONRT_SECURE_DIR is the host's folder (default: cell1's).
  secure-setup:
    image: sonrt:0.1.0
    profiles: ["setup"]
    user: "0"
    entrypoint: ["sh", "-c"]
    command:
      - install -d -o 1000 -g 1000 -m 700 /secure && install -o 1000 -g 1000 -m 600 /from/credentials.txt /from/*.json5 /from/*.pem /from/router.key /secure/
    volumes:
      - ${SONRT_SECURE_DIR:-~/.sonrt/secure/cell1}:/from:ro
      - secure:/secure

  # The cell's own router (`sonrt router`, the router `sonrt up` embeds), from the image the services
  # build (no build key of its own, so that the override file can swap the image).
  router:
    image: sonrt:0.1.0
    restart: unless-stopped
    # it enforces the cell's access control (docs/security.md); its config names the credentials dictionary
    command: ["router", "--listen", "tls/[::]:7447", "--config", "/secure/router.json5"]
    environment:
      SONRT_ZENOH_CONNECT: tls/localhost:7447 # its healthcheck connects to itself,
      SONRT_ZENOH_CONFIG: /secure/operator.json5 # as the operator (the router holds every password anyway)
      SONRT_ZENOH_LEASE_MS: ${SONRT_ZENOH_LEASE_MS:-3000}
    volumes:
      - secure:/secure:ro
    ports:
      # services on other hosts connect here: SONRT_ZENOH_CONNECT=tls/<this host>:7447 (docs/deployment.md)
      - "${SONRT_ROUTER_PORT:-7447}:7447"
    healthcheck:
      <<: *liveliness-check
      interval: 5s
      start_period: 10s
      test: ["CMD", "python", "-m", "sonrt_tools.health", "--timeout", "3"]

  sim_arm:
    <<: *sonrt-service
    command: ["run", "sim_arm"]
    environment:
      <<: *sonrt-environment
      SONRT_ZENOH_CONFIG: /secure/sim_arm.json5
      SONRT_SIM_REALTIME: ${SONRT_SIM_REALTIME:-0}
    volumes:
      - secure:/secure:ro
    healthcheck:
      <<: *liveliness-check
      test: ["CMD", "python", "-m", "sonrt_tools.health", "arm", "camera", "sim"]

  sorter:
    <<: *sonrt-service
    command: ["run", "sorter"]
    environment:
      <<: *sonrt-environment
      SONRT_ZENOH_CONFIG: /secure/sorter.json5
    volumes:
      - secure:/secure:ro
    healthcheck:
      <<: *liveliness-check
      test: ["CMD", "python", "-m", "sonrt_tools.health", "sorter"]

  perception:
    <<: *sonrt-service
    command: ["run", "perception"]
    environment:
      <<: *sonrt-environment
      SONRT_ZENOH_CONFIG: /secure/perception.json5
    volumes:
      - calibration:/data/calibration:ro
      - secure:/secure:ro
    healthcheck:
      <<: *liveliness-check
      test: ["CMD", "python", "-m", "sonrt_tools.health", "perception"]

  motion:
    <<: *sonrt-service
    command: ["run", "motion"]
    environment:
      <<: *sonrt-environment
      SONRT_ZENOH_CONFIG: /secure/motion.json5
    volumes:
      - calibration:/data/calibration:ro
      - secure:/secure:ro
    healthcheck:
      <<: *liveliness-check
      test: ["CMD", "python", "-m", "sonrt_tools.health", "motion"]

  # Only listens: nothing depends on it. Start it with the cell so it sees every job from its first event.
  recorder:
    <<: *sonrt-service
    command: ["run", "recorder"]
    environment:
      <<: *sonrt-environment
      SONRT_ZENOH_CONFIG: /secure/recorder.json5
      SONRT_RECORDINGS_DIR: /data/recordings
      # a viewer to stream to as well, e.g. rerun+http://host.docker.internal:9876/proxy (empty: files only)
      SONRT_RERUN_CONNECT: ${SONRT_RERUN_CONNECT:-}
    extra_hosts:
      - "host.docker.internal:host-gateway"
    volumes:
      - recordings:/data/recordings
      - calibration:/data/calibration:ro
      - secure:/secure:ro
    healthcheck:
      <<: *liveliness-check
      test: ["CMD", "python", "-m", "sonrt_tools.health", "recorder"]

  executive:
    <<: *sonrt-service
    command: ["run", "executive"]
    environment:
      <<: *sonrt-environment
      SONRT_ZENOH_CONFIG: /secure/executive.json5
      SONRT_API_HOST: 0.0.0.0
      SONRT_API_PORT: "8080"
      SONRT_EXECUTIVE_DB: /data/executive/jobs.sqlite3
      # The REST API's tokens (docs/security.md): scripts/docker-up.sh passes this host's operator token;
      # with none given, the executive makes one in its volume, at SONRT_API_TOKEN_HOME.
      SONRT_API_TOKEN:
      SONRT_API_VIEWER_TOKEN:
      SONRT_API_TOKEN_HOME: /data/executive/api-token
    ports:
      - "${SONRT_API_PORT:-8080}:8080"
    volumes:
      - executive:/data/executive
      - calibration:/data/calibration
      - secure:/secure:ro
    healthcheck:
      <<: *liveliness-check
      # healthy when the API answers and reports every service it depends on alive
      test:
        - CMD
        - python
        - -c
        - "import json, sys, urllib.request; sys.exit(0 if json.load(urllib.request.urlopen('http://127.0.0.1:8080/health', timeout=5))['ok'] else 1)"

volumes:
  recordings: # the recorder's <cell>/<job_id>.rrd files (the executive fetches them over the bus)
  executive: # the executive's SQLite job history
  calibration: # the camera calibration in force (the executive writes it)
  secure: # the bus's credentials and the router's access control (secure-setup writes them)
