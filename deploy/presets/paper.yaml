# The paper's training: offline window workers on the hardware trials (the compose replay
# service ingests the shipped database deploy/trials/hardware-trials.mcap) plus a recorder
# growing the database with simulated compliant trials, and one online environment copy of the
# snake.
description: offline workers on hardware + simulated trials, recorder, 1 snake env actor, 300 s
duration: 300
services: [learner, replay, offline, recorder, actor]
overrides:
  actor:
    replicas: 1
  recorder:
    args: ["--seconds", "10"]
evaluation:
  kind: snake
  trials: 2
  seconds: 5
