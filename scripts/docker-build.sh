#!/usr/bin/env bash
# Build the sonrt image (every service and the router) on any Docker engine, with or without a registry.
#   scripts/docker-build.sh                 base from Debian's packages (scripts/docker-base.sh), wheels
#                                           downloaded by the host and served to the build on loopback
#   scripts/docker-build.sh --base python:3.11-slim-bookworm --pypi
#                                           a machine with a registry, whose containers reach PyPI
# --tag TAG (default sonrt:0.1.0, the compose file's image). Prints the image's size and the build time.
# --low-priority: yield the CPU to everything else on the machine (the test suite builds the image beside
#   the other tests): nice 19 for the host's steps, and the lowest CPU weight for the build's containers
#   where the builder takes one (the legacy builder's --cpu-shares; BuildKit has no such option).
#
# Why the wheels come from the host: a container need not trust what the host trusts. Where outgoing
# TLS passes a proxy whose CA only the host has (this project's machines), pip in a build container
# fails certificate checks, with or without --network host. The host downloads the locked wheels into
# .whl/ (kept, so a rebuild downloads nothing new) and serves them on 127.0.0.1 while the build runs.
set -euo pipefail
cd "$(dirname "$0")/.."

base=sonrt-base:bookworm
tag=sonrt:0.1.0
pypi=0
low_priority=0
while [ $# -gt 0 ]; do
  case "$1" in
    --base) base="$2"; shift 2 ;;
    --tag) tag="$2"; shift 2 ;;
    --pypi) pypi=1; shift ;;
    --low-priority) low_priority=1; shift ;;
    *) echo "docker-build: unknown argument $1" >&2; exit 2 ;;
  esac
done

start=$(date +%s)
build_args=(--build-arg "BASE=$base" --tag "$tag")
if [ "$low_priority" -eq 1 ]; then
  renice -n 19 -p $$ >/dev/null  # this script and all it starts (debootstrap, pip download)
  # The RUN steps run in containers, outside this process tree: they get the lowest weight (2 of 1024).
  if docker build --help 2>/dev/null | grep -q -- '--cpu-shares'; then
    build_args+=(--cpu-shares 2)
  fi
fi
[ "$base" != sonrt-base:bookworm ] || ./scripts/docker-base.sh "$base"

server_pid=""
trap '[ -z "$server_pid" ] || kill "$server_pid" 2>/dev/null || true' EXIT
if [ "$pypi" -eq 0 ]; then
  python=python3
  [ -x .venv/bin/python ] && python=.venv/bin/python
  build_requires="$("$python" -c "import tomllib; print(' '.join(tomllib.load(open('pyproject.toml', 'rb'))['build-system']['requires']))")"
  echo "docker-build: downloading the locked wheels into .whl/"
  # shellcheck disable=SC2086  # build_requires is a list of requirement strings without spaces
  "$python" -m pip download -q --only-binary=:all: -d .whl -r requirements.txt -c constraints.txt $build_requires
  # A fixed address: it is part of the build arguments, and so of the dependency layer's cache key.
  port=47781
  "$python" -m http.server --bind 127.0.0.1 --directory .whl "$port" >/dev/null 2>&1 &
  server_pid=$!
  for _ in $(seq 50); do
    "$python" -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:$port/', timeout=1)" 2>/dev/null && break
    sleep 0.1  # the server is starting: poll until it answers
  done
  build_args+=(--network host
    --build-arg "PIP_OPTIONS=--no-index --find-links http://127.0.0.1:$port/ --trusted-host 127.0.0.1")
fi

echo "docker-build: building $tag on $base"
docker build "${build_args[@]}" .
size=$(docker image inspect -f '{{.Size}}' "$tag")
echo "docker-build: built $tag: $((size / 1000000)) MB in $(( $(date +%s) - start )) s"
