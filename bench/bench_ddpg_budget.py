"""What a reference budget costs here: the phases of one DDPG/TD3 env step, in one process.

The loop of ``services/learner/ddpg_local.py`` (the replay learner's update with a local buffer)
spends each env step on: the env's ``step`` (random actions: the physics alone), the actor's
exploring action, and one update of batch ``B``. Each phase is timed alone, for the reference's
500-1000-500 networks (batch 32, as the arm-track preset) and for 256x256 (batch 256), so the
hours a reference budget needs at one update per env step follow without running it:
``steps x (env + act + update)``. ``--updates-per-call K`` times one batch of K*B split in K
updates (what larger batches with more updates per step would trade).

    .venv/bin/python bench/bench_ddpg_budget.py --env seasnake/ArmTrack-v0 --seconds 20

Prints one JSON line per phase and network, then the budget table.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import torch

from seasnake.common.envs import make_env
from seasnake.common.flat_observation import flat_observation_dim
from seasnake.services.learner.ddpg import DDPGAgent, DDPGSettings, ReplayBuffer, check_batch

NETWORKS = {
    "500-1000-500, batch 32": {
        "actor_hidden": (500, 1000, 500), "critic_hidden": (500, 1000, 500),
        "critic_last_activation": "tanh", "batch_size": 32,
    },
    "256x256, batch 256": {"actor_hidden": (256, 256), "critic_hidden": (256, 256)},
}  # fmt: skip
#: The reference budgets (env steps): the arm's 15,000 episodes of at most 100 steps; the
#: snake-target preset's 1800-s run is budgeted in seconds, so only its rate is shown.
BUDGETS = {"arm: 15,000 episodes x 100 steps": 1_500_000}


def rate(function, seconds: float) -> float:
    """Calls per second of ``function`` over about ``seconds`` (after one warm-up call)."""
    function()
    count, began = 0, time.perf_counter()
    while time.perf_counter() - began < seconds:
        function()
        count += 1
    return count / (time.perf_counter() - began)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="seasnake/ArmTrack-v0")
    parser.add_argument("--seconds", type=float, default=20.0, help="per phase")
    parser.add_argument("--algorithm", default="ddpg", choices=["ddpg", "td3"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(json.dumps({"load_average": os.getloadavg(), "threads": 1, "env": args.env}))
    env = make_env(args.env, {})
    space = env.action_space
    low, high = space.low.astype(np.float32), space.high.astype(np.float32)
    obs_dim = flat_observation_dim(env.observation_space, "bench")
    env.reset(seed=0)
    space.seed(0)

    def env_step() -> None:
        _, _, terminated, truncated, _ = env.step(space.sample())
        if terminated or truncated:
            env.reset()

    env_rate = rate(env_step, args.seconds)
    print(json.dumps({"phase": "env step", "per_s": round(env_rate, 1)}))
    buffer = ReplayBuffer(obs_dim, low.size, 10_000, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5_000):
        obs = rng.normal(size=obs_dim).astype(np.float32)
        buffer.add(obs, rng.uniform(low, high), float(rng.normal()), obs, False)
    rows = []
    for name, fields in NETWORKS.items():
        settings = DDPGSettings(algorithm=args.algorithm, **fields)
        agent = DDPGAgent(obs_dim, low, high, settings)
        obs = rng.normal(size=obs_dim).astype(np.float32)
        act_rate = rate(lambda agent=agent, obs=obs: agent.actor.act(obs), args.seconds / 2)

        def one_update(agent=agent, size=settings.batch_size) -> None:
            agent.update(check_batch(buffer.sample_arrays(size), obs_dim, low, high))

        update_rate = rate(one_update, args.seconds)
        per_step = 1 / env_rate + 1 / act_rate + 1 / update_rate
        row = {
            "network": name, "act_per_s": round(act_rate, 1),
            "updates_per_s": round(update_rate, 1), "env_steps_per_s_one_update_each": round(
                1 / per_step, 1),
        }  # fmt: skip
        for budget, steps in BUDGETS.items():
            row[f"hours for {budget}"] = round(steps * per_step / 3600, 2)
        rows.append(row)
        print(json.dumps(row))
    env.close()
    print(json.dumps({"load_average_end": os.getloadavg()}))


if __name__ == "__main__":
    main()
