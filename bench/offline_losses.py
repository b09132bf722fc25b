"""Which policy loss makes offline training on the hardware trials converge: a measurement.

The offline actor's own code path (``seasnake.services.actors.offline.logged_batch`` and
``seasnake.services.actors.a3c.compute_gradient``) in one process, without the bus: a fresh window
policy
(the learner's seed-0 initial weights, Adam lr 1e-4, clipping with ``--max-grad-norm``) learns from
uniformly sampled 89-step episodes of all 6 windows of the 16 hardware trials, one gradient per
sampled episode start (as ``seasnake actor offline`` does). For each loss it prints entropy,
policy/value loss and gradient norm over the updates, then (``--eval-trials``) the greedy
policy's cycles/m on simulated arenas (``seasnake.common.evaluation.evaluate``, lower is better).

    .venv/bin/python bench/offline_losses.py --updates 10000 --eval-trials 3 --eval-seconds 10
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]

from seasnake.common.model import ActorCritic, window_policy_spec  # noqa: E402
from seasnake.common.window_mdp import cut_episode, valid_starts  # noqa: E402
from seasnake.services.actors.a3c import compute_gradient  # noqa: E402
from seasnake.services.actors.offline import logged_batch  # noqa: E402
from seasnake.services.actors.settings import A3CSettings  # noqa: E402
from seasnake.services.replay.ingest import load_paths  # noqa: E402

TRIALS = REPO.parent / "shared" / "data" / "hardware-trials"
LENGTH = 89


def sample(trials: list, starts: list[np.ndarray], rng: np.random.Generator):
    """One episode start, all 6 windows: states (6, L, 7), actions (6, L), rewards (6, L)."""
    i = int(rng.integers(len(trials)))
    k0 = int(starts[i][int(rng.integers(len(starts[i])))])
    episodes = [cut_episode(trials[i], w, k0, LENGTH) for w in range(6)]
    return (
        np.stack([e.states for e in episodes]),
        np.stack([e.actions for e in episodes]),
        np.stack([e.rewards for e in episodes]),
    )


def train(settings: A3CSettings, updates: int, max_grad_norm: float, seed: int, trials, starts):
    torch.manual_seed(0)  # the learner's initial weights (LearnerSettings.seed 0)
    model = ActorCritic(window_policy_spec())
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    rng = np.random.default_rng(seed)
    rows, window = [], []
    for update in range(1, updates + 1):
        states, actions, rewards = sample(trials, starts, rng)
        obs, logged, returns = logged_batch(model, states, actions, rewards, settings)
        grad, stats = compute_gradient(model, obs, logged, returns, settings)
        norm = float(np.linalg.norm(grad))
        if max_grad_norm and norm > max_grad_norm:
            grad = grad * (max_grad_norm / (norm + 1e-6))
        model.load_flat_grads(grad)
        optimizer.step()
        window.append((stats.policy_loss, stats.value_loss, stats.entropy, stats.grad_norm))
        if update % max(1, updates // 10) == 0:
            p, v, e, g = (list(c) for c in zip(*window, strict=True))
            rows.append(
                {
                    "update": update,
                    "policy_loss": statistics.fmean(p),
                    "value_loss": statistics.fmean(v),
                    "entropy": statistics.fmean(e),
                    "grad_norm_p50": statistics.median(g),
                    "grad_norm_max": max(g),
                }
            )
            window = []
    return model, rows


def action_histogram(model: ActorCritic, trials) -> list[float]:
    """Share of each greedy action over every logged window state."""
    states = np.concatenate([t.window_states.reshape(-1, 7) for t in trials])
    with torch.no_grad():
        dist, _ = model(torch.as_tensor(states, dtype=torch.float32))
    counts = np.bincount(dist.probs.argmax(-1).numpy(), minlength=9)
    return (counts / counts.sum()).round(3).tolist()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=10_000)
    parser.add_argument(
        "--losses", default="a3c,awr,crr_binary,truncated_is", help="comma-separated"
    )
    parser.add_argument("--offline-lambda", default="0.95", help="a number, or 'none'")
    parser.add_argument("--max-grad-norm", type=float, default=0.0, help="learner clip, 0 = off")
    parser.add_argument("--awr-beta", type=float, default=A3CSettings().awr_beta)
    parser.add_argument("--eval-trials", type=int, default=0)
    parser.add_argument("--eval-seconds", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save", type=Path, default=None, help="folder for each loss's weights")
    args = parser.parse_args()
    torch.set_num_threads(1)
    loaded = load_paths([TRIALS])
    trials = [t for t in loaded.trials if len(valid_starts(t, LENGTH))]
    starts = [valid_starts(t, LENGTH) for t in trials]
    lam = None if args.offline_lambda == "none" else float(args.offline_lambda)
    results = {}
    for loss in args.losses.split(","):
        settings = A3CSettings(
            offline_policy_loss=loss, offline_lambda=lam, awr_beta=args.awr_beta
        ).for_logged_data()
        began = time.perf_counter()
        model, rows = train(settings, args.updates, args.max_grad_norm, args.seed, trials, starts)
        took = time.perf_counter() - began
        print(
            f"== {loss} (lambda {lam}, awr_beta {args.awr_beta}, clip {args.max_grad_norm}):"
            f" {took:.0f} s"
        )
        for row in rows:
            print("  " + "  ".join(f"{k} {v:.4g}" for k, v in row.items()))
        result = {"rows": rows, "greedy_actions": action_histogram(model, trials)}
        print("  greedy action shares on the logged states:", result["greedy_actions"])
        if args.save:
            args.save.mkdir(parents=True, exist_ok=True)
            torch.save(model.state_dict(), args.save / f"{loss}.pt")
        if args.eval_trials:
            from seasnake.common.evaluation import evaluate

            scored = evaluate(model, trials=args.eval_trials, seed=0, seconds=args.eval_seconds)
            result["eval"] = scored.to_json()
            print(f"  eval cycles/m {np.round(scored.trials, 2).tolist()} mean {scored.mean:.2f}")
        results[loss] = result
    if args.eval_trials:
        from seasnake.common.evaluation import evaluate

        compliant = evaluate(
            "compliant", trials=args.eval_trials, seed=0, seconds=args.eval_seconds
        )
        print(
            f"== compliant cycles/m {np.round(compliant.trials, 2).tolist()} "
            f"mean {compliant.mean:.2f}"
        )
        results["compliant"] = {"eval": compliant.to_json()}
    print(json.dumps({k: v.get("eval", {}).get("mean") for k, v in results.items()}))


if __name__ == "__main__":
    main()
