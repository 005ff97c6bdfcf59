# One image for every sonrt service; the compose file picks the service with `sonrt run <name>`.
FROM python:3.11-slim-bookworm

# EGL/Mesa: MuJoCo renders the wrist camera headless (MUJOCO_GL=egl) through PyOpenGL, which loads
# libEGL and libOpenGL; Mesa's EGL and DRI drivers render in software where the host has no GPU.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libgl1 libgles2 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/sonrt
COPY pyproject.toml constraints.txt README.md ./
COPY sonrt ./sonrt
COPY schemas ./schemas
COPY services ./services
RUN pip install --no-cache-dir -c constraints.txt .

# An unprivileged user; /data holds the recordings and the executive's job history (volumes in compose).
RUN useradd --create-home --uid 1000 sonrt \
    && mkdir -p /data/recordings /data/executive \
    && chown -R sonrt:sonrt /data
USER sonrt

ENV MUJOCO_GL=egl \
    SONRT_ZENOH_CONNECT=tcp/router:7447 \
    SONRT_RECORDINGS_DIR=/data/recordings \
    SONRT_EXECUTIVE_DB=/data/executive/jobs.sqlite3 \
    RERUN_ANALYTICS=0 \
    PYTHONUNBUFFERED=1
ENTRYPOINT ["sonrt"]
CMD ["up"]
