# The trajectory-tracking seed's UR5 task: seasnake/ArmTrack-v0 learned with DDPG from replay.
# The seed's hyperparameters where the replay learner takes them: learning rates 1e-3, gamma 0.9,
# tau 0.01, batch 32, buffer 100,000. Its networks (500-1000-500, tanh on the critic's last hidden
# layer) are not yet expressible (the replay learner's MLPs have two hidden layers): 256 x 256
# here. Two exploring env actors (Gaussian noise, 20 % of the +-0.5 rad range) stream every
# transition. Track the result with `seasnake eval-track --policy RUN_DIR/checkpoints`.
description: DDPG on seasnake/ArmTrack-v0 from replay (2 exploring actors, ddpg learner), 600 s
duration: 600
services: [learner, replay, actor]
overrides:
  learner:
    args: ["--kind", "ddpg", "--env", "seasnake/ArmTrack-v0",
           "--checkpoint-every-updates", "2000", "--keep-checkpoints", "100",
           "--ddpg", '{"actor_hidden": [256, 256], "critic_hidden": [256, 256], "gamma": 0.9, "tau": 0.01, "actor_lr": 0.001, "critic_lr": 0.001, "batch_size": 32}']
  replay:
    environment:
      SEASNAKE_REPLAY_TABLES: '[{"name": "seasnake/ArmTrack-v0", "max_size": 100000, "min_size_to_sample": 1000, "samples_per_insert": 32, "error_buffer": 512}]'
      SEASNAKE_REPLAY_SAMPLE_TIMEOUT_S: "0.2"
  actor:
    replicas: 2
    environment:
      SEASNAKE_ENV_ID: seasnake/ArmTrack-v0
      SEASNAKE_EXPLORE: "true"
      SEASNAKE_EXPLORATION: '{"noise": "gaussian", "sigma": 0.2, "random_steps": 1000, "max_steps_per_update": 1.0}'
evaluation:
  kind: gym
  env: seasnake/ArmTrack-v0
  episodes: 5
