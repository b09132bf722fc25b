# The README's `make up`: the project's main job, in short. The learner trains the paper's
# window policy (Adam 1e-4, the compose default) through the real services, offline. Replay
# ingests the shipped 16 hardware trials (deploy/trials/hardware-trials.mcap) and 40 simulated
# compliant trials with randomized gains, generated on the first run (about a minute on 2
# cores) and cached (services/launcher/sim_database.py). Two `offline` workers sample 89-step
# episodes of all 6 windows of 6 random simulated trials and starts per gradient (--source sim:
# the robot's motion-capture positions jump by up to 20 cm between steps, so its per-step
# rewards are mostly noise; with them the policy jammed more often). At the end the final
# policy (greedy) meets the compliant controller and the open loop on 10 simulated 15-s peg
# arrays from identical starts; all three are printed with a paired comparison, and Figure 4
# goes to <run-dir>/fig4.png. Why the simulated trials: docs/results.md, "The main job".
# The whole experiment is `seasnake experiment paper --out DIR` (docs/results.md).
description: the snake's window policy trained offline on robot + simulated trials, then vs compliant and open loop
duration: 120
services: [learner, replay, offline]
overrides:
  offline:
    replicas: 2
    args: ["--source", "sim"]
sim_database:
  trials: 40
  seconds: 15
  seed: 1
evaluation:
  kind: snake
  trials: 10
  seconds: 15
  seed: 0
