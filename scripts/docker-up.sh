#!/usr/bin/env bash
# Start the whole cell on this machine's Docker engine and wait until every container is healthy:
# builds the image first (scripts/docker-build.sh: no registry needed; cached layers make a rebuild
# with unchanged sources take seconds), then `compose up -d`.
#   scripts/docker-up.sh [--no-build] [--timeout S]
# Compose v2 (`docker compose`) would do the waiting itself (`up -d --wait`); Debian bookworm's compose
# is v1 (docker-compose 1.29), which has no --wait, so this script polls each container's health, for
# either. COMPOSE_PROJECT_NAME, SONRT_API_PORT and SONRT_ROUTER_PORT choose the project and host ports.
set -euo pipefail
cd "$(dirname "$0")/.."

build=1
timeout_s=240
while [ $# -gt 0 ]; do
  case "$1" in
    --no-build) build=0; shift ;;
    --timeout) timeout_s="$2"; shift 2 ;;
    *) echo "docker-up: unknown argument $1" >&2; exit 2 ;;
  esac
done

if docker compose version >/dev/null 2>&1; then
  compose=(docker compose)
elif command -v docker-compose >/dev/null; then
  compose=(docker-compose)
else
  echo "docker-up: no compose tool: install Docker Compose (Debian: apt-get install docker-compose)" >&2
  exit 1
fi

[ "$build" -eq 0 ] || ./scripts/docker-build.sh
start=$(date +%s)
python=python3
[ -x .venv/bin/python ] && python=.venv/bin/python
# The REST API's operator token is this host's (sonrt.credentials: SONRT_API_TOKEN, its file, or
# ~/.sonrt/api-token, made now if missing), so that `sonrt sort` here is let in; compose passes it on.
if [ -z "${SONRT_API_TOKEN:-}" ]; then
  SONRT_API_TOKEN="$("$python" -m sonrt.credentials --print-operator-token)"
  export SONRT_API_TOKEN
fi
# The bus's credentials and access control (docs/security.md): this host's folder, made now if missing
# (the operator's client config stays here), copied into the stack's `secure` volume for the services.
cell="${SONRT_CELL:-cell1}"
export SONRT_SECURE_DIR="${SONRT_SECURE_DIR:-$HOME/.sonrt/secure/$cell}"
[ -f "$SONRT_SECURE_DIR/router.json5" ] || "$python" -m sonrt_tools.cli secure init --dir "$SONRT_SECURE_DIR" --cell "$cell"
"${compose[@]}" run --rm secure-setup >/dev/null
"${compose[@]}" up -d --no-build
mapfile -t containers < <("${compose[@]}" ps -q)
echo "docker-up: waiting for ${#containers[@]} containers to be healthy (at most ${timeout_s} s)"
while true; do
  waiting=()
  for id in "${containers[@]}"; do
    read -r name state health < <(docker inspect -f '{{.Name}} {{.State.Status}} {{if .State.Health}}{{.State.Health.Status}}{{else}}none{{end}}' "$id")
    if [ "$state" = exited ] || [ "$state" = dead ] || [ "$health" = unhealthy ]; then
      echo "docker-up: ${name#/} is $state/$health; its last lines:" >&2
      docker logs --tail 20 "$id" >&2 || true
      exit 1
    fi
    [ "$health" = healthy ] || { [ "$health" = none ] && [ "$state" = running ]; } || waiting+=("${name#/}")
  done
  [ ${#waiting[@]} -eq 0 ] && break
  if [ $(( $(date +%s) - start )) -ge "$timeout_s" ]; then
    echo "docker-up: not healthy after ${timeout_s} s: ${waiting[*]}" >&2
    exit 1
  fi
  sleep 1  # poll: compose v1 has no event to wait on for health
done
echo "docker-up: the cell is up in $(( $(date +%s) - start )) s; its API: http://127.0.0.1:${SONRT_API_PORT:-8080} (\`sonrt sort\`, docs/deployment.md)"
