# `make up ARGS="-p cartpole"`: a short session that learns visibly on 2 cores and stops by
# itself (the default before the snake became `make up`'s job).
# Two CartPole-v1 environment copies train the learner's network (built from CartPole's spaces)
# with the paper's A3C worker (89-step rollouts, gamma 0.995, entropy 0.01); transitions stream
# to the replay server. Mean return climbs from ~20 towards 500 within about a minute.
description: CartPole-v1 A3C smoke session (2 env actors, learner, replay), 90 s
duration: 90
services: [learner, replay, actor]
overrides:
  learner:
    args: ["--env", "CartPole-v1", "--lr", "0.001"]
  actor:
    replicas: 2
    environment:
      SEASNAKE_ENV_ID: CartPole-v1
evaluation:
  kind: gym
  env: CartPole-v1
  episodes: 5
