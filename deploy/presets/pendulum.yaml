# DDPG from replay on Pendulum-v1, the standard continuous task whose DDPG return is known
# (about -150 to -200 after ~20k steps). One exploring env actor (deterministic policy +
# Gaussian noise, 1000 random steps first) streams transitions; the replay table lets the
# learner sample at most 256 transitions per inserted one (one batch-256 update per env step,
# CleanRL's ratio) once it holds 1000; the ddpg learner publishes the actor's weights.
description: DDPG on Pendulum-v1 from replay (exploring env actor, ddpg learner, replay), 420 s
duration: 420
services: [learner, replay, actor]
overrides:
  learner:
    args: ["--kind", "ddpg", "--env", "Pendulum-v1", "--checkpoint-every-updates", "1000", "--keep-checkpoints", "100",
           "--ddpg", '{"actor_hidden": [64, 64], "critic_hidden": [64, 64]}']
  replay:
    environment:
      SEASNAKE_REPLAY_TABLES: '[{"name": "Pendulum-v1", "max_size": 200000, "min_size_to_sample": 1000, "samples_per_insert": 256, "error_buffer": 2048}]'
      SEASNAKE_REPLAY_SAMPLE_TIMEOUT_S: "0.2"
  actor:
    replicas: 1
    environment:
      SEASNAKE_ENV_ID: Pendulum-v1
      SEASNAKE_EXPLORE: "true"
      SEASNAKE_EXPLORATION: '{"noise": "gaussian", "sigma": 0.1, "random_steps": 1000, "max_steps_per_update": 1.0}'
evaluation:
  kind: gym
  env: Pendulum-v1
  episodes: 5
