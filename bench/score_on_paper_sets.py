"""Score a window policy on the paper's evaluation sets, paired with the committed baselines.

Set A (``evaluation_seeds(0, 30)``) and held-out set B (``evaluation_seeds(20261215, 30)``), 15 s,
greedy and sampled, against the compliant, open-loop and offline-policy scores of the same
arrays in ``docs/paper/results.json`` (deterministic, so scoring them again gives the same
numbers). Prints one JSON line per set and mode and writes them all to ``--out``.

    .venv/bin/python bench/score_on_paper_sets.py docs/paper/policies/online-ppo.pt \\
        --out runs/score-online-ppo.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from seasnake.services.experiments.online_ppo import score_against

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "paper" / "results.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--sets", default="set_b,set_a")
    parser.add_argument("--modes", default="greedy,sampled")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    sets = json.loads(RESULTS.read_text())["evaluation"]["sets"]
    document: dict[str, dict[str, object]] = {}
    for name in args.sets.split(","):
        reference = sets[name]
        for mode in args.modes.split(","):
            began = time.monotonic()
            offline = reference["learned" if mode == "greedy" else "learned_sampled"]
            scored = score_against(
                args.policy, seed=reference["seed"], trials=len(reference["arena_seeds"]),
                seconds=reference["seconds"], workers=args.workers, greedy=mode == "greedy",
                baselines={
                    "compliant": reference["compliant"]["trials"],
                    "open_loop": reference["open_loop"]["trials"],
                    "offline": offline["trials"],
                },
            )  # fmt: skip
            if scored["arena_seeds"] != reference["arena_seeds"]:
                raise RuntimeError(f"{name}: not the arrays of {RESULTS}")
            row = {
                "policy": scored["policy"],
                **{f"vs_{label}": comparison for label, comparison in scored["vs"].items()},
                "seconds": round(time.monotonic() - began, 1),
            }
            document[f"{name}:{mode}"] = row
            shown = {**row, "policy": {k: v for k, v in row["policy"].items() if k != "trials"}}
            print(name, mode, json.dumps(shown, default=str), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(document, indent=1, default=str))


if __name__ == "__main__":
    main()
