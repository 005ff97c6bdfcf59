# The router as eclipse/zenoh instead of the cell's own, for a machine that can pull it:
#   docker compose -f docker-compose.yml -f docker-compose.eclipse-zenoh.yml up -d --wait
# Untested on this project's machines, which cannot pull it. Its health comes from zenohd's REST
# plugin (on the container's loopback only: not published) read with the image's busybox wget.
services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/[::]:7447", "--no-multicast-scouting", "--rest-http-port", "127.0.0.1:8000"]
    healthcheck:
      test: ["CMD-SHELL", "wget -qO- http://127.0.0.1:8000/@/local/router >/dev/null || exit 1"]
