# One image for every seasnake service (learner, replay, actors); compose picks the command.
#   docker compose -f deploy/compose.yaml build
FROM python:3.11-slim

# curl: the compose health checks read the status keys through the router's REST plugin.
# build-essential: pybullet compiles from source where no wheel fits the platform.
RUN apt-get update \
    && apt-get install -y --no-install-recommends curl build-essential \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md ./
COPY common ./common
COPY services ./services
COPY cli ./cli

# CPU torch from PyTorch's index (pinned as in pyproject), then the project itself.
RUN pip install --no-cache-dir --index-url https://download.pytorch.org/whl/cpu torch==2.13.0 \
    && pip install --no-cache-dir . \
    && apt-get purge -y build-essential && apt-get autoremove -y

ENV PYTHONUNBUFFERED=1 \
    SEASNAKE_ZENOH_CONNECT=tcp/router:7447
VOLUME ["/data"]
CMD ["seasnake", "--help"]
