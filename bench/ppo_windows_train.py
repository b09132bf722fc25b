"""Train the window policy online with PPO in one process (``services/learner/ppo_windows.py``).

Resumable: run the same command again and it goes on from ``--out``'s newest checkpoint.

    .venv/bin/python bench/ppo_windows_train.py --out runs/ppo-scratch --iterations 240
    .venv/bin/python bench/ppo_windows_train.py --out runs/ppo-offline \\
        --start docs/paper/policies/offline-final.pt
"""

from __future__ import annotations

import argparse
from pathlib import Path

from seasnake.common.checkpoints import load_policy
from seasnake.common.model import ActorCritic
from seasnake.services.learner.ppo_windows import PPOSettings, train


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--start", type=Path, help="a window-policy checkpoint (default: scratch)")
    parser.add_argument("--iterations", type=int, default=PPOSettings().iterations)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-exploring-starts", action="store_true")
    parser.add_argument(
        "--select-by", choices=["greedy", "sampled"], default=PPOSettings().select_by,
        help="which validation score picks best.pt",
    )  # fmt: skip
    args = parser.parse_args()
    settings = PPOSettings(iterations=args.iterations, seed=args.seed, select_by=args.select_by)
    if args.no_exploring_starts:
        settings = settings.model_copy(update={"start_amplitude": None, "start_frequency": None})
    start = load_policy(args.start) if args.start else None
    if start is not None and not isinstance(start, ActorCritic):
        parser.error(f"{args.start} is not a window policy")
    train(settings, args.out, start)


if __name__ == "__main__":
    main()
