# seasnake: the distributed A3C training service, one container per process.
#
#   docker compose -f deploy/compose.yaml up --scale actor=4
#   curl http://localhost:8000/seasnake/default/learner/status      # the REST plugin
#
# `seasnake up` runs these same services as local processes (same commands, environment and
# replicas) around an embedded router that stands in for `router`; see deploy/presets/.
# Configuration is by SEASNAKE_* environment variables (common/bus_settings.py,
# services/learner/settings.py, `seasnake actor KIND --help`).
name: seasnake

x-seasnake: &seasnake
  image: seasnake:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  restart: unless-stopped
  environment: &bus
    SEASNAKE_ZENOH_CONNECT: tcp/router:7447
    SEASNAKE_NAMESPACE: ${SEASNAKE_NAMESPACE:-default}
  depends_on: &needs-learner
    learner:
      condition: service_healthy
    replay:
      condition: service_healthy
  labels: &actor-labels
    org.seasnake.stop-order: "0"

x-window: &window
  <<: *seasnake
  command: ["seasnake", "actor", "window", "--body-id", "body-0"]

services:
  router:
    image: eclipse/zenoh:1.10.0
    command: ["-l", "tcp/0.0.0.0:7447", "--rest-http-port", "8000", "--no-multicast-scouting"]
    ports:
      - "7447:7447"
      - "8000:8000"
    restart: unless-stopped
    labels:
      org.seasnake.local: router

  learner:
    <<: *seasnake
    command: ["seasnake", "learner", "--checkpoint-dir", "/data/checkpoints"]
    environment:
      <<: *bus
      SEASNAKE_LEARNER_LR: ${SEASNAKE_LEARNER_LR:-0.0001}
    volumes:
      - checkpoints:/data/checkpoints
    depends_on:
      router:
        condition: service_started
    stop_grace_period: 30s
    labels:
      org.seasnake.status-key: learner/status
      org.seasnake.stop-order: "2"
    healthcheck:
      test: ["CMD-SHELL", "curl -sf http://router:8000/seasnake/$${SEASNAKE_NAMESPACE}/learner/status | grep -q version"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 30s

  replay:
    <<: *seasnake
    # the project's own trial database (deploy/trials/, also inside the image at this path);
    # `seasnake up` maps the bind mount to the installed copy
    command: ["seasnake", "replay", "--data-dir", "/data/replay",
              "--ingest", "/opt/seasnake/trials/hardware-trials.mcap"]
    volumes:
      - replay-data:/data/replay
      - ./trials:/opt/seasnake/trials:ro
    depends_on:
      router:
        condition: service_started
    stop_grace_period: 30s
    labels:
      org.seasnake.status-key: replay/status
      org.seasnake.stop-order: "3"
    healthcheck:
      test: ["CMD-SHELL", "curl -sf http://router:8000/seasnake/$${SEASNAKE_NAMESPACE}/replay/status | grep -q '{'"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 30s

  # environment copies, `docker compose up --scale actor=N`
  actor:
    <<: *seasnake
    command: ["seasnake", "actor", "env"]
    environment:
      <<: *bus
      SEASNAKE_ENV_ID: ${SEASNAKE_ENV_ID:-seasnake/SnakeWindows-v0}
    deploy:
      replicas: 2

  # one simulated snake whose 6 windows are the window-N services (the paper's structure)
  body:
    <<: *seasnake
    command: ["seasnake", "actor", "body", "--body-id", "body-0"]
    labels:
      org.seasnake.stop-order: "1"

  window-0:
    <<: *window
    environment: {<<: *bus, SEASNAKE_WINDOW: "0"}
  window-1:
    <<: *window
    environment: {<<: *bus, SEASNAKE_WINDOW: "1"}
  window-2:
    <<: *window
    environment: {<<: *bus, SEASNAKE_WINDOW: "2"}
  window-3:
    <<: *window
    environment: {<<: *bus, SEASNAKE_WINDOW: "3"}
  window-4:
    <<: *window
    environment: {<<: *bus, SEASNAKE_WINDOW: "4"}
  window-5:
    <<: *window
    environment: {<<: *bus, SEASNAKE_WINDOW: "5"}

  # the paper's offline training on the trial database
  offline:
    <<: *seasnake
    command: ["seasnake", "actor", "offline"]
    deploy:
      replicas: 2

  # compliant-controller trials in the simulator, uploaded to replay (the database grows)
  recorder:
    <<: *seasnake
    command: ["seasnake", "actor", "recorder", "--seconds", "15"]
    deploy:
      replicas: 1

volumes:
  checkpoints: {}
  replay-data: {}
