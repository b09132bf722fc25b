"""SB3's DDPG and TD3 on seasnake/SnakeTarget-v0 against the same algorithm in seasnake.

    nice -n 10 python bench/peers/sb3_snake_target.py --steps 20000 --seeds 0 --out /tmp/sb3.json

Every learner gets the same env-step budget, seeds, network (the seed's MLP 2 x 64 ReLU for
actor and critic), gamma 0.99, batch 256, tau 0.005, 1000 uniformly random first steps and
Ornstein-Uhlenbeck exploration (sigma 0.2 of the half-range, theta 0.15); each final policy is
scored on the fixed evaluation seeds (``EVAL_SEEDS``: mean return, success rate = episodes
ending within the env's success radius of the target) and timed (wall-clock of training).
``--which`` picks among sb3-ddpg, sb3-td3, seasnake-ddpg, seasnake-td3 (the in-process loop
of ``services/learner/ddpg_local.py``: the replay learner's update with a local buffer).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from seasnake.services.learner.ddpg_local import EVAL_SEEDS, evaluate, make_env, train_local

ENV = "seasnake/SnakeTarget-v0"
HIDDEN = [64, 64]


def run_sb3(algorithm: str, steps: int, seed: int) -> tuple[dict, float]:
    from stable_baselines3 import DDPG, TD3
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

    env = make_env(ENV)
    dim = env.action_space.shape[0]
    noise = OrnsteinUhlenbeckActionNoise(np.zeros(dim), 0.2 * np.ones(dim), theta=0.15)
    cls = {"ddpg": DDPG, "td3": TD3}[algorithm]
    model = cls(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        buffer_size=1_000_000,
        learning_starts=1000,
        batch_size=256,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        action_noise=noise,
        policy_kwargs={"net_arch": HIDDEN},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    started = time.monotonic()
    model.learn(total_timesteps=steps)
    wall = time.monotonic() - started
    score = evaluate(lambda obs: model.predict(obs, deterministic=True)[0], ENV, EVAL_SEEDS)
    env.close()
    return asdict(score), wall


def run_seasnake(algorithm: str, steps: int, seed: int) -> tuple[dict, float]:
    from seasnake.common.exploration import ExplorationSettings
    from seasnake.services.learner.ddpg import DDPGSettings

    settings = DDPGSettings(
        algorithm=algorithm, actor_hidden=tuple(HIDDEN), critic_hidden=tuple(HIDDEN)
    )
    exploration = ExplorationSettings(noise="ou", sigma=0.2, random_steps=1000)
    started = time.monotonic()
    agent, _ = train_local(
        ENV, steps, settings, exploration, seed=seed, learning_starts=1000, eval_every=10**9
    )
    wall = time.monotonic() - started  # includes one final evaluation (10 episodes)
    score = evaluate(agent.actor.act, ENV, EVAL_SEEDS)
    return asdict(score), wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument(
        "--which", nargs="+", default=["sb3-ddpg", "sb3-td3", "seasnake-ddpg", "seasnake-td3"]
    )
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = json.loads(args.out.read_text()) if args.out.exists() else []
    for name in args.which:
        library, algorithm = name.split("-")
        for seed in args.seeds:
            runner = run_sb3 if library == "sb3" else run_seasnake
            score, wall = runner(algorithm, args.steps, seed)
            row = {"learner": name, "seed": seed, "env_steps": args.steps, "wall_s": wall, **score}
            print(json.dumps(row), flush=True)
            rows.append(row)
            args.out.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
