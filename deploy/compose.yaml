# seasnake: the distributed A3C training service, one container per process, all from the
# project's own image (deploy/Dockerfile; `make image` builds it, also where Docker Hub is not
# reachable).
#
#   docker compose -f deploy/compose.yaml up -d                   # router, learner, replay, 2 actors
#   docker compose -f deploy/compose.yaml up -d --scale actor=4   # more environment copies
#   docker compose -f deploy/compose.yaml --profile paper up -d   # + offline workers, recorder
#   docker compose -f deploy/compose.yaml --profile windows up -d # + one snake body, 6 windows
#   seasnake status --connect tls/127.0.0.1:7447 --credentials deploy/credentials/reader
#
# Actors on other machines: deploy/multi-host.md (their own router joined to this one).
# `seasnake up` runs these same services as local processes (same commands, environment and
# replicas; it ignores profiles) around a supervised `seasnake router` child that stands in for
# `router`; see deploy/presets/. Configuration is by SEASNAKE_* environment variables
# (common/bus_settings.py, services/learner/settings.py, `seasnake actor KIND --help`).
#
# SECURE BY DEFAULT: the router speaks TLS only, every process authenticates with its own
# certificate (mutual TLS) and the router's access control grants each identity only what its
# role needs (common/access_policy.py, docs/security.md). The credentials are the project's own
# (`seasnake certs`), laid out for compose by deploy/credentials.sh (once, before `up`):
#   deploy/credentials.sh deploy/credentials     # router/, learner/, replay/, actors/, reader/
# Each service gets only its own identity, as a compose secret (/run/secrets/<name>); the actor
# services share a pool of actor identities (actors/actor-N) and each replica claims a free one
# (services/actors/identity_pool.py), so `--scale actor=N` works up to the pool's size.
# Insecure (plain TCP, no access control; a trusted network only), said explicitly:
#   docker compose -f deploy/compose.yaml -f deploy/compose.insecure.yaml up -d
# Prometheus text endpoints of the learner and replay (opt-in, host loopback only):
#   docker compose -f deploy/compose.yaml -f deploy/compose.metrics.yaml up -d

# Every service's defaults (an actor's: router, learner and replay replace environment, secrets
# and volumes with their own).
x-seasnake: &seasnake
  image: ${SEASNAKE_IMAGE:-seasnake:latest}
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  init: true
  restart: unless-stopped
  environment: &actor-bus
    SEASNAKE_ZENOH_CONNECT: tcp/router:7447  # spoken as tls/ with credentials
    SEASNAKE_NAMESPACE: ${SEASNAKE_NAMESPACE:-default}
    SEASNAKE_CREDENTIALS: /run/secrets/actors  # a pool: each replica claims one identity
    SEASNAKE_CREDENTIALS_CLAIMS: /claims
  secrets: [actors]
  volumes:
    - actor-claims:/claims
  depends_on: &needs-learner
    learner:
      condition: service_healthy
    replay:
      condition: service_healthy
  stop_grace_period: 10s
  labels: &actor-labels
    org.seasnake.stop-order: "0"

x-window: &window
  <<: *seasnake
  command: ["seasnake", "actor", "window", "--body-id", "body-0"]
  profiles: ["windows"]

services:
  # the project's Zenoh router (`seasnake router`); SEASNAKE_ROUTER_CONNECT joins another host's
  # router (deploy/multi-host.md), SEASNAKE_ROUTER_MAX_GRADIENT_RATE sets its per-identity
  # gradient rate limit (empty: the default, docs/security.md). Documented alternative: image
  # eclipse/zenoh:1.10.0 with command ["-l", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
  # (then no health check).
  router:
    <<: *seasnake
    command: ["seasnake", "router", "--listen", "tcp/0.0.0.0:7447"]
    environment:
      SEASNAKE_ROUTER_CONNECT: ${SEASNAKE_ROUTER_CONNECT:-}
      SEASNAKE_ROUTER_MAX_GRADIENT_RATE: ${SEASNAKE_ROUTER_MAX_GRADIENT_RATE:-}
      SEASNAKE_CREDENTIALS: /run/secrets/router
    secrets: [router]
    volumes: []
    ports:
      - "${SEASNAKE_ROUTER_ADDRESS:-0.0.0.0}:${SEASNAKE_ROUTER_PORT:-7447}:7447"
    depends_on: []
    labels:
      org.seasnake.local: router
      org.seasnake.stop-order: "4"
    healthcheck:
      test: ["CMD", "seasnake", "status", "--connect", "tls/127.0.0.1:7447", "--require", "router",
             "--credentials", "/run/secrets/router", "--timeout", "20"]
      interval: 10s
      timeout: 120s  # a loaded 2-core machine: a check is slow, not failed
      retries: 10
      start_period: 300s

  learner:
    <<: *seasnake
    stop_grace_period: 30s  # time for the final checkpoint / flush on a loaded machine
    command: ["seasnake", "learner", "--checkpoint-dir", "/data/checkpoints"]
    environment:
      SEASNAKE_ZENOH_CONNECT: tcp/router:7447
      SEASNAKE_NAMESPACE: ${SEASNAKE_NAMESPACE:-default}
      SEASNAKE_CREDENTIALS: /run/secrets/learner
      SEASNAKE_LEARNER_LR: ${SEASNAKE_LEARNER_LR:-0.0001}
      SEASNAKE_LEARNER_CHECKPOINT_EVERY_S: ${SEASNAKE_LEARNER_CHECKPOINT_EVERY_S:-60}
    secrets: [learner]
    volumes:
      - checkpoints:/data/checkpoints
    depends_on:
      router:
        condition: service_healthy
    labels:
      org.seasnake.status-key: learner/status
      org.seasnake.stop-order: "2"
    healthcheck:
      test: ["CMD-SHELL", "seasnake status --require learner --credentials /run/secrets/learner
             --timeout 20 --json > /dev/null"]
      interval: 10s
      timeout: 120s  # a loaded 2-core machine: a check is slow, not failed
      retries: 10
      start_period: 300s

  replay:
    <<: *seasnake
    stop_grace_period: 30s  # time for the final checkpoint / flush on a loaded machine
    # the project's own trial database (deploy/trials/, also inside the image at this path);
    # `seasnake up` maps the bind mount to the installed copy
    command: ["seasnake", "replay", "--data-dir", "/data/replay",
              "--ingest", "/opt/seasnake/trials/hardware-trials.mcap"]
    environment:
      SEASNAKE_ZENOH_CONNECT: tcp/router:7447
      SEASNAKE_NAMESPACE: ${SEASNAKE_NAMESPACE:-default}
      SEASNAKE_CREDENTIALS: /run/secrets/replay
    secrets: [replay]
    volumes:
      - replay-data:/data/replay
      - ./trials:/opt/seasnake/trials:ro
    depends_on:
      router:
        condition: service_healthy
    labels:
      org.seasnake.status-key: replay/status
      org.seasnake.stop-order: "3"
    healthcheck:
      test: ["CMD-SHELL", "seasnake status --require replay --credentials /run/secrets/replay
             --timeout 20 --json > /dev/null"]
      interval: 10s
      timeout: 120s  # a loaded 2-core machine: a check is slow, not failed
      retries: 10
      start_period: 300s

  # environment copies, `docker compose up --scale actor=N`
  actor:
    <<: *seasnake
    command: ["seasnake", "actor", "env"]
    environment:
      <<: *actor-bus
      SEASNAKE_ENV_ID: ${SEASNAKE_ENV_ID:-seasnake/SnakeWindows-v0}
    deploy:
      replicas: 2

  # one simulated snake whose 6 windows are the window-N services (the paper's structure)
  body:
    <<: *seasnake
    command: ["seasnake", "actor", "body", "--body-id", "body-0"]
    profiles: ["windows"]
    labels:
      org.seasnake.stop-order: "1"

  window-0:
    <<: *window
    environment: {<<: *actor-bus, SEASNAKE_WINDOW: "0"}
  window-1:
    <<: *window
    environment: {<<: *actor-bus, SEASNAKE_WINDOW: "1"}
  window-2:
    <<: *window
    environment: {<<: *actor-bus, SEASNAKE_WINDOW: "2"}
  window-3:
    <<: *window
    environment: {<<: *actor-bus, SEASNAKE_WINDOW: "3"}
  window-4:
    <<: *window
    environment: {<<: *actor-bus, SEASNAKE_WINDOW: "4"}
  window-5:
    <<: *window
    environment: {<<: *actor-bus, SEASNAKE_WINDOW: "5"}

  # the paper's offline training on the trial database
  offline:
    <<: *seasnake
    command: ["seasnake", "actor", "offline"]
    profiles: ["paper"]
    deploy:
      replicas: 2

  # compliant-controller trials in the simulator, uploaded to replay (the database grows)
  recorder:
    <<: *seasnake
    command: ["seasnake", "actor", "recorder", "--seconds", "15"]
    profiles: ["paper"]
    deploy:
      replicas: 1

volumes:
  checkpoints: {}
  replay-data: {}
  actor-claims: {}  # the actor replicas' identity claims (flock files; nothing to keep)

# deploy/credentials.sh's layout; SEASNAKE_CREDENTIALS_DIR points elsewhere (host B's folder)
secrets:
  router:
    file: ${SEASNAKE_CREDENTIALS_DIR:-./credentials}/router
  learner:
    file: ${SEASNAKE_CREDENTIALS_DIR:-./credentials}/learner
  replay:
    file: ${SEASNAKE_CREDENTIALS_DIR:-./credentials}/replay
  actors:
    file: ${SEASNAKE_CREDENTIALS_DIR:-./credentials}/actors
