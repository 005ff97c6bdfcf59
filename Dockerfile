# One image for every sonrt service and for the cell's Zenoh router; the compose file picks one with its
# command (`sonrt run <service>`, `sonrt router`).
#
# BASE: any Debian bookworm image with Python 3.11. The default is the public one (a machine with a
# registry builds as usual). A machine without a registry builds a base from Debian's packages first:
# scripts/docker-build.sh does both (scripts/docker-base.sh: debootstrap, then `docker import`).
#
# Few instructions, on purpose: on a fuse-overlayfs engine (this project's machines) every instruction
# costs 10-15 s of container create and commit, whatever it does.
ARG BASE=python:3.11-slim-bookworm
FROM ${BASE}

# PIP_OPTIONS: e.g. "--no-index --find-links http://127.0.0.1:47781/ --trusted-host 127.0.0.1", a
# wheelhouse the host serves (scripts/docker-build.sh) where a build container cannot reach PyPI.
ARG PIP_OPTIONS=""

# SONRT_ZENOH_CONNECT: the compose router, the one place the containers' endpoint is set (the compose
# files inherit it; the router's own healthcheck overrides it with localhost).
ENV PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    MUJOCO_GL=egl \
    SONRT_ZENOH_CONNECT=tls/router:7447 \
    SONRT_RECORDINGS_DIR=/data/recordings \
    SONRT_EXECUTIVE_DB=/data/executive/jobs.sqlite3 \
    RERUN_ANALYTICS=0 \
    PYTHONUNBUFFERED=1

# EGL/Mesa: MuJoCo renders the wrist camera headless (MUJOCO_GL=egl) through PyOpenGL, which loads
# libEGL and libOpenGL; Mesa's EGL and DRI drivers render in software where the host has no GPU.
# libgomp: Pinocchio's OpenMP. libusb: librealsense (the RealSense driver). The local base already has
# them all (and python3-venv); the public one gets them here.
# A venv: Debian's own python3 refuses system-wide pip installs (PEP 668), and both bases behave alike.
# An unprivileged user; /data holds the recordings, the executive's job history and the calibration
# (volumes in compose).
RUN packages="libgomp1 libquadmath0 libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libgl1 libgles2 libusb-1.0-0" \
    && if ! dpkg-query -W $packages >/dev/null 2>&1; then \
        apt-get update \
        && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $packages \
        && rm -rf /var/lib/apt/lists/*; \
    fi \
    && python3 -m venv /opt/venv \
    && useradd --create-home --uid 1000 sonrt \
    && mkdir -p /data/recordings /data/executive /data/calibration \
    && chown -R sonrt:sonrt /data

WORKDIR /opt/sonrt
ENTRYPOINT ["sonrt"]
CMD ["up"]

# The locked dependencies first, in their own layer: it depends only on these two files, so a change
# to the sources (or to pyproject.toml) rebuilds in a minute, not in five.
# Then, in the same layer (so they never reach the image), what no service uses: the 38 robots of
# example-robot-data other than the Panda, the C++ headers, static libraries and CMake files of
# Pinocchio's stack, and the rerun viewer's binary (the viewer runs on the host: `sonrt view`). About
# 0.9 GB of 2.5; each layer's commit walks every file on a fuse-overlayfs engine.
COPY requirements.txt constraints.txt ./
RUN pip install --no-cache-dir $PIP_OPTIONS -r requirements.txt -c constraints.txt \
    && site=$(python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])') \
    && find "$site/cmeel.prefix/share/example-robot-data/robots" -mindepth 1 -maxdepth 1 ! -name panda_description -exec rm -rf {} + \
    && rm -rf "$site/cmeel.prefix/include" "$site/cmeel.prefix/share/cmake" "$site/rerun_cli/rerun" \
    && find "$site/cmeel.prefix" -name '*.a' -delete

# The sources (.dockerignore keeps out what the services do not need: tests, docs, benchmarks).
COPY . ./
RUN pip install --no-cache-dir --no-deps $PIP_OPTIONS . && rm -rf build
USER sonrt
