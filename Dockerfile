# One image for every sonrt service; the compose file picks the service with `sonrt run <name>`.
FROM python:3.11-slim-bookworm

# EGL/Mesa: MuJoCo renders the wrist camera headless (MUJOCO_GL=egl).
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/sonrt
COPY pyproject.toml constraints.txt README.md ./
COPY sonrt ./sonrt
COPY schemas ./schemas
COPY services ./services
RUN pip install --no-cache-dir -c constraints.txt .

ENV MUJOCO_GL=egl \
    SONRT_ZENOH_CONNECT=tcp/router:7447 \
    PYTHONUNBUFFERED=1
ENTRYPOINT ["sonrt"]
CMD ["up"]
