#!/usr/bin/env bash
# Set up a machine for sonrt: Debian packages, then .venv (created or reused) with the locked Python packages.
set -euo pipefail
cd "$(dirname "$0")/.."

# EGL/Mesa: headless MuJoCo rendering (MUJOCO_GL=egl). With a Docker engine and no compose tool: Debian's
# docker-compose, which the Docker tests and scripts/docker-up.sh start the stack with.
debian_packages=(libegl1 libegl-mesa0 libgl1-mesa-dri)
# Headless Chromium and its driver: the operator console's browser tests (tests/services/executive/test_console.py).
debian_packages+=(chromium chromium-driver)
# libusb: librealsense (pyrealsense2, the RealSense driver and its tests) will not import without it.
debian_packages+=(libusb-1.0-0)
# The REST benchmarks' clients: curl (bench/api_latency.py) and strace (bench/rest_strace.py). No test needs them.
debian_packages+=(curl strace)
if command -v docker >/dev/null && ! docker compose version >/dev/null 2>&1; then
  debian_packages+=(docker-compose)
fi
missing=()
for pkg in "${debian_packages[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
# A Debian python3 without its venv module cannot create .venv (python3-venv brings ensurepip).
python3 -c "import ensurepip, venv" 2>/dev/null || missing+=(python3-venv)
if [ ${#missing[@]} -gt 0 ]; then
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  echo "setup: installing Debian packages: ${missing[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -c constraints.txt -e '.[test]'
echo "setup: ready (.venv)"
