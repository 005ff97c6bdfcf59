# A real cell (docs/hardware.md), on top of docker-compose.yml: the Franka driver and the RealSense driver
# fill the arm and camera roles in place of sim_arm, and every service reads the real cell's cell.yaml
# (robot: fr3, drivers: franka and realsense, its shelf, its camera mount).
#   SONRT_CELL_CONFIG_FILE=/path/to/cell.yaml SONRT_FRANKA_HOST=172.16.0.2 \
#     docker-compose -f docker-compose.yml -f docker-compose.hardware.yml up -d
# (scripts/docker-up.sh makes the bus's credentials first: run it once, or `sonrt secure init`.)
# franka runs on the host's network: FCI is a direct link to the robot's own port, with UDP both ways every
# 1 ms, which Docker's bridge NAT would delay; from there it reaches the router on the port the router
# publishes. realsense gets the host's USB bus (a camera replugged appears in the same folder).

x-cell-config: &cell-config ${SONRT_CELL_CONFIG_FILE:?the real cell's cell.yaml (robot fr3, drivers franka and realsense)}:/config/cell.yaml:ro

services:
  sim_arm:
    profiles: ["sim"] # not started: the drivers are the arm and the camera

  franka:
    image: sonrt:0.1.0
    restart: unless-stopped
    command: ["run", "franka"]
    network_mode: host
    environment:
      SONRT_CELL: ${SONRT_CELL:-cell1}
      SONRT_LOG_LEVEL: ${SONRT_LOG_LEVEL:-INFO}
      SONRT_ZENOH_LEASE_MS: ${SONRT_ZENOH_LEASE_MS:-3000}
      SONRT_ZENOH_CONNECT: tls/localhost:${SONRT_ROUTER_PORT:-7447} # the router's published port (its certificate names localhost)
      SONRT_ZENOH_CONFIG: /secure/franka.json5
      SONRT_CELL_CONFIG: /config/cell.yaml
      SONRT_FRANKA_HOST: ${SONRT_FRANKA_HOST:-172.16.0.2}
      SONRT_FRANKA_REALTIME: ${SONRT_FRANKA_REALTIME:-enforce}
      SONRT_FRANKA_LAG_LIMIT_RAD: ${SONRT_FRANKA_LAG_LIMIT_RAD:-0.02} # the contract's; franky-sim's servo needs 0.3
    # libfranka's 1 kHz loop asks for SCHED_FIFO (realtime: enforce) and locked memory; an engine that may
    # not grant them (a rootless or nested one, as on the machine these files are tested on) refuses to
    # start the container: there SONRT_FRANKA_RTPRIO=0, SONRT_FRANKA_MEMLOCK at its limit (bytes) and
    # SONRT_FRANKA_REALTIME=ignore (a simulator only)
    cap_add: [SYS_NICE]
    ulimits:
      rtprio: ${SONRT_FRANKA_RTPRIO:-99}
      memlock: ${SONRT_FRANKA_MEMLOCK:--1}
    volumes:
      - secure:/secure:ro
      - *cell-config
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      interval: 10s
      timeout: 15s
      retries: 5
      start_period: 20s
      test: ["CMD", "python", "-m", "sonrt_tools.health", "arm"]

  realsense:
    image: sonrt:0.1.0
    restart: unless-stopped
    command: ["run", "realsense"]
    environment:
      SONRT_CELL: ${SONRT_CELL:-cell1}
      SONRT_LOG_LEVEL: ${SONRT_LOG_LEVEL:-INFO}
      SONRT_ZENOH_LEASE_MS: ${SONRT_ZENOH_LEASE_MS:-3000}
      SONRT_ZENOH_CONFIG: /secure/realsense.json5
      SONRT_CELL_CONFIG: /config/cell.yaml
      SONRT_REALSENSE_SERIAL: ${SONRT_REALSENSE_SERIAL:-}
    # USB character devices (major 189) of the bus mounted below: a camera plugged in later is reachable
    device_cgroup_rules: ["c 189:* rmw"]
    volumes:
      - secure:/secure:ro
      - *cell-config
      - /dev/bus/usb:/dev/bus/usb
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      interval: 10s
      timeout: 15s
      retries: 5
      start_period: 20s
      test: ["CMD", "python", "-m", "sonrt_tools.health", "camera"]

  sorter:
    environment: { SONRT_CELL_CONFIG: /config/cell.yaml }
    volumes: [*cell-config]
  perception:
    environment: { SONRT_CELL_CONFIG: /config/cell.yaml }
    volumes: [*cell-config]
  motion:
    environment: { SONRT_CELL_CONFIG: /config/cell.yaml }
    volumes: [*cell-config]
  recorder:
    environment: { SONRT_CELL_CONFIG: /config/cell.yaml }
    volumes: [*cell-config]
  executive:
    environment: { SONRT_CELL_CONFIG: /config/cell.yaml }
    volumes: [*cell-config]
