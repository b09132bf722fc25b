# The paper's decentralized structure online: one simulated snake (`body`) whose 6 windows are
# separate A3C workers sharing the learner's window policy, transitions streamed to replay.
description: body + 6 window workers on seasnake/SnakeWindows-v0, learner, replay, 180 s
duration: 180
services: [learner, replay, body, "window-*"]
evaluation:
  kind: snake
  trials: 2
  seconds: 5
