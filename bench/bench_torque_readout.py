"""What the motors' torque readout costs against bare physics, and why it is read every sub-step.

Same arena and recorded commands as ``bench_env.py``; least CPU time of ``--repeat``
interleaved runs of ``--steps`` control steps:

- ``bare``: the joint commands and 8 ``stepSimulation`` calls per control step;
- ``read_all``: plus one ``getJointStates`` of the 16 joints after every sub-step (what
  :meth:`SnakeWorld.step` does);
- ``read_lateral``: the 8 lateral joints after every sub-step, all 16 after the last one (an
  alternative measured, not used);
- ``world``: :meth:`SnakeWorld.step` itself (readout, skin, sensors).

Then the swing of the motors' torque inside a control step, which is why one reading per step
will not do: |last sub-step - mean over the step| against |mean| of the lateral joints.

    .venv/bin/python bench/bench_torque_readout.py [--steps 400] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pybullet as pb

from seasnake.common.envs.snake_windows import SnakeWindowsEnv
from seasnake.common.shape_control import NO_CHANGE

ARENA = 3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()

    env = SnakeWindowsEnv(episode_seconds=args.steps * np.pi / 160 + 1)
    env.reset(options={"arena_seed": ARENA})
    commands = []
    for _ in range(args.steps):
        env.step(np.full(6, NO_CHANGE))
        commands.append(env.controller.angles)
    world = env.world
    lateral = [j for j in range(16) if j % 2 == 0]
    swings: list[np.ndarray] = []

    def run(mode: str) -> float:
        env.reset(options={"arena_seed": ARENA})
        body, client = world.body, world.client
        assert body is not None
        start = time.process_time()
        for command in commands:
            if mode == "world":
                world.step(command)
                continue
            body.command(command)
            readings = []
            for sub in range(8):
                pb.stepSimulation(client)
                if mode == "read_all":
                    readings.append(body.motor_torques())
                elif mode == "read_lateral":
                    joints = body.joints if sub == 7 else lateral
                    readings.append(pb.getJointStates(body.body_id, joints, physicsClientId=client))
            if mode == "read_all":
                swings.append(np.array(readings)[:, lateral])
        return time.process_time() - start

    modes = ["bare", "read_all", "read_lateral", "world"]
    times: dict[str, list[float]] = {mode: [] for mode in modes}
    for _ in range(args.repeat):
        for mode in modes:
            times[mode].append(run(mode))
    env.close()
    bare = min(times["bare"])
    torques = np.array(swings)  # (runs * steps, 8 sub-steps, 8 lateral joints)
    mean = torques.mean(axis=1)
    report = {
        "ms_per_control_step": {m: round(min(t) / args.steps * 1e3, 3) for m, t in times.items()},
        "over_bare": {m: round(min(t) / bare, 3) for m, t in times.items()},
        "lateral_mean_abs_tau_p90": round(float(np.percentile(np.abs(mean), 90)), 2),
        "lateral_last_minus_mean_p90": round(
            float(np.percentile(np.abs(torques[:, -1] - mean), 90)), 2
        ),
    }
    print(json.dumps(report))


if __name__ == "__main__":
    main()
