# The README's `make up`: the project's main job, in short. The learner trains the paper's
# window policy (Adam 1e-4, the compose default) through the real services from the shipped
# hardware trial database (deploy/trials/hardware-trials.mcap, which compose's replay ingests):
# two `offline` workers sample 89-step episodes of all 6 windows of random trials and starts.
# At the end the final policy meets the compliant controller on 3 simulated 15-s peg arrays
# from identical starts; both scores are printed and Figure 4 goes to <run-dir>/fig4.png.
# The whole experiment is `seasnake experiment paper --out DIR` (docs/results.md).
description: the snake's window policy trained offline on the shipped trials, then vs compliant
duration: 120
services: [learner, replay, offline]
overrides:
  offline:
    replicas: 2
evaluation:
  kind: snake
  trials: 3
  seconds: 15
