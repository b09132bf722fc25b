# Opt-in override of deploy/compose.yaml: the learner's and the replay server's Prometheus text
# endpoints (`--metrics-port`, common/metrics.py: the numbers of their status, read at every
# scrape), published on the host's loopback only (read-only, unauthenticated plain HTTP):
#   docker compose -f deploy/compose.yaml -f deploy/compose.metrics.yaml up -d
#   curl -s http://127.0.0.1:9464/metrics    # learner (seasnake_learner_*)
#   curl -s http://127.0.0.1:9465/metrics    # replay  (seasnake_replay_*)
# A Prometheus on the same host scrapes those two targets; one in the compose network scrapes
# learner:9464 and replay:9465. SEASNAKE_METRICS_ADDRESS=0.0.0.0 publishes them to the network.
services:
  learner:
    environment:
      SEASNAKE_LEARNER_METRICS_PORT: "9464"
      SEASNAKE_LEARNER_METRICS_HOST: 0.0.0.0  # inside the container; published below
    ports:
      - "${SEASNAKE_METRICS_ADDRESS:-127.0.0.1}:${SEASNAKE_LEARNER_METRICS_PUBLISH:-9464}:9464"
  replay:
    environment:
      SEASNAKE_REPLAY_METRICS_PORT: "9465"
      SEASNAKE_REPLAY_METRICS_HOST: 0.0.0.0
    ports:
      - "${SEASNAKE_METRICS_ADDRESS:-127.0.0.1}:${SEASNAKE_REPLAY_METRICS_PUBLISH:-9465}:9465"
