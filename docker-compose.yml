# The whole cell: a Zenoh router and one container per service, all from one image.
# Services connect to tcp/router:7447; each is healthy once its liveliness token is on the router.
x-sonrt-service: &sonrt-service
  build: .
  image: sonrt:0.1.0
  restart: unless-stopped
  environment:
    SONRT_ZENOH_CONNECT: tcp/router:7447
    SONRT_CELL: ${SONRT_CELL:-cell1}
  depends_on:
    router:
      condition: service_started

services:
  router:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    command: ["--listen", "tcp/[::]:7447", "--no-multicast-scouting"]
    ports:
      - "7447:7447"

  sorter:
    <<: *sonrt-service
    command: ["run", "sorter"]
    healthcheck:
      test: ["CMD", "sonrt", "health", "sorter"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 10s
