#!/usr/bin/env bash
# Build a Debian bookworm base image from Debian's packages, for a machine that cannot pull
# python:3.11-slim-bookworm (no registry): debootstrap a minimal root file system with Python 3.11,
# its venv module and the EGL/Mesa libraries MuJoCo renders with, then `docker import` it.
#   scripts/docker-base.sh [--rebuild] [IMAGE]     (IMAGE default sonrt-base:bookworm)
# An image already there with the same packages is kept (layer caching for everything built on it) unless --rebuild.
set -euo pipefail
cd "$(dirname "$0")/.."

rebuild=0
image=sonrt-base:bookworm
for arg in "$@"; do
  case "$arg" in
    --rebuild) rebuild=1 ;;
    -*) echo "docker-base: unknown option $arg" >&2; exit 2 ;;
    *) image="$arg" ;;
  esac
done

packages=python3,python3-venv,ca-certificates,libgomp1,libquadmath0,libegl1,libegl-mesa0,libgl1-mesa-dri,libopengl0,libgl1,libgles2,libusb-1.0-0
message="debootstrap bookworm minbase + $packages"
# An image of this package list is kept; one of another (built before a package was added) is rebuilt.
if [ "$rebuild" -eq 0 ] && [ "$(docker image inspect -f '{{.Comment}}' "$image" 2>/dev/null)" = "$message" ]; then
  echo "docker-base: $image is there (--rebuild to build it again)"
  exit 0
fi

sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"
if ! command -v debootstrap >/dev/null; then
  echo "docker-base: installing debootstrap"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends debootstrap >/dev/null
fi

mirror="${DEBIAN_MIRROR:-http://deb.debian.org/debian}"
rootfs="$(mktemp -d)"
trap '$sudo rm -rf "$rootfs"' EXIT
start=$(date +%s)
echo "docker-base: debootstrap bookworm from $mirror into $rootfs"
$sudo debootstrap --variant=minbase --include="$packages" bookworm "$rootfs" "$mirror" >"$rootfs.log" 2>&1 \
  || { tail -20 "$rootfs.log" >&2; exit 1; }
rm -f "$rootfs.log"
# What an image needs no copy of: downloaded packages, package lists, docs and man pages.
$sudo rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/* \
  "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/locale/*
$sudo tar -C "$rootfs" -c . | docker import \
  --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8' \
  --change 'CMD ["/bin/bash"]' \
  --message "$message" - "$image" >/dev/null
size=$(docker image inspect -f '{{.Size}}' "$image")
echo "docker-base: built $image: $((size / 1000000)) MB in $(( $(date +%s) - start )) s"
