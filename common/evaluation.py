"""The paper's evaluation in simulation: gait cycles per metre over seeded peg arrays.

Every controller evaluated with the same ``seed`` meets the same arrays from identical starts
(trial ``i`` uses arena ``evaluation_seeds(seed, trials)[i]``, the body resting in the pose of the
controller's first command): the compliant controller in compliant mode with the robot's gains,
a learned policy through ``seasnake/SnakeWindows-v0``, each window choosing its increment from
its own state row (greedy by default). Scores are
:func:`seasnake.common.window_mdp.cycles_per_metre`
(lower is better); ``variance`` is the population variance over the trials, as the paper's
Figure 4 reports mean and variance.

Arena seeds live in their own stream, apart from :func:`seasnake.common.sim_trials.trial_seed`, so
an
evaluation never reuses the arrays of a training database generated with the same seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from seasnake.common.process_pool import pool_imap
from seasnake.common.window_mdp import cycles_per_metre

if TYPE_CHECKING:
    from collections.abc import Callable

    from seasnake.common.model import ActorCritic

COMPLIANT = "compliant"
#: Every window choosing action 4 ("no change") at every step: the serpenoid of the
#: controller's initial desired shape, with no feedback (the calibration baseline).
OPEN_LOOP = "open-loop"
NO_CHANGE = 4


def evaluation_seeds(seed: int, trials: int) -> list[int]:
    """Arena seeds of an evaluation: the same for every controller compared."""
    return [
        int(np.random.SeedSequence([int(seed), i, 0xE7A1]).generate_state(1)[0] & 0x7FFFFFFF)
        for i in range(trials)
    ]


@dataclass
class EvalResult:
    """Per-trial cycles per metre of one controller, with their mean and variance."""

    name: str
    trials: list[float]
    arena_seeds: list[int] = field(default_factory=list)
    progress: list[float] = field(default_factory=list)  # ground-plane metres per trial

    @property
    def mean(self) -> float:
        finite = [v for v in self.trials if math.isfinite(v)]
        return float(np.mean(finite)) if finite else math.nan

    @property
    def variance(self) -> float:
        finite = [v for v in self.trials if math.isfinite(v)]
        return float(np.var(finite)) if finite else math.nan

    def to_json(self) -> dict[str, object]:
        """The ``--json`` shape: trials, mean, variance (NaN as null), and the arena seeds."""

        def clean(value: float) -> float | None:
            return float(value) if math.isfinite(value) else None

        return {
            "trials": [clean(v) for v in self.trials],
            "mean": clean(self.mean),
            "variance": clean(self.variance),
            "arena_seeds": list(self.arena_seeds),
            "progress": [clean(v) for v in self.progress],
        }


def _load(policy: str | Path | ActorCritic) -> tuple[str, ActorCritic | None]:
    if isinstance(policy, str) and policy in (COMPLIANT, OPEN_LOOP):
        return policy, None
    if isinstance(policy, str | Path):
        from seasnake.common.checkpoints import latest_checkpoint, load_policy

        path = Path(policy)
        if path.is_dir():  # a learner's checkpoint folder: its newest checkpoint
            path = latest_checkpoint(path) or path / "learner-*.pt"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such checkpoint (or use 'compliant')")
        name, model = path.name, load_policy(path)
    else:
        name, model = "policy", policy
    _check_fits_windows(model)
    return name, model


def _check_fits_windows(model: ActorCritic) -> None:
    """A learned policy must be a per-window one (7-number state in, 9 increments out); a
    network trained on another environment is a clear ValueError before any simulation."""
    from seasnake.common.model import window_policy_spec

    spec, want = model.spec, window_policy_spec()
    fields = ("obs_dim", "action_kind", "n_actions")
    if all(getattr(spec, f) == getattr(want, f) for f in fields) and spec.rows > 0:
        return
    got = ", ".join(f"{f} {getattr(spec, f)!r}" for f in (*fields, "rows"))
    raise ValueError(
        f"the policy does not fit seasnake/SnakeWindows-v0 ({got}; expected a row "
        f"policy with obs_dim {want.obs_dim} and {want.n_actions} discrete actions)"
    )


def _ground_progress(positions: np.ndarray) -> float:
    delta = positions[-1, [0, 2]] - positions[0, [0, 2]]
    return float(math.hypot(*delta))


def _compliant_positions(arena_seed: int, seconds: float) -> np.ndarray:
    from seasnake.common.sim_trials import run_compliant_trial

    trial = run_compliant_trial(arena_seed, seconds, randomize_gains=False)
    return trial.position


class WindowPolicy(Protocol):
    """Anything that chooses the windows' actions: ``act((6, 7) states, greedy) -> (6,)``."""

    def act(self, obs: np.ndarray, greedy: bool = False) -> np.ndarray: ...


def policy_positions(
    model: WindowPolicy | None, arena_seed: int, seconds: float, greedy: bool
) -> np.ndarray:
    """Positions of a policy's run in ``SnakeWindows-v0`` (a learned ``model``, or any
    :class:`WindowPolicy`), or of the open loop (``None``), from the nominal start."""
    import torch

    from seasnake.common.envs.snake_windows import SnakeWindowsEnv

    torch.manual_seed(arena_seed)
    env = SnakeWindowsEnv(episode_seconds=seconds)
    try:
        obs, info = env.reset(options={"arena_seed": arena_seed})
        positions = [info["position"]]
        done = False
        while not done:
            if model is None:
                actions = np.full(len(obs), NO_CHANGE, dtype=np.int64)
            else:
                actions = model.act(obs, greedy=greedy)
            obs, _, terminated, truncated, info = env.step(actions)
            positions.append(info["position"])
            done = terminated or truncated
    finally:
        env.close()
    # Position when each step began, as a trial database stores it.
    return np.array(positions[:-1])


def evaluate(
    policy: str | Path | ActorCritic,
    trials: int = 15,
    seed: int = 0,
    greedy: bool = True,
    seconds: float = 15.0,
    on_trial: Callable[[int, float], None] | None = None,
) -> EvalResult:
    """Score ``policy`` ("compliant", "open-loop", a checkpoint file or folder, or a model) over
    ``trials`` arenas; ``on_trial(index, cycles_per_m)`` after each (progress)."""
    _check_counts(trials, seconds)
    name, model = _load(policy)
    if model is not None:
        model.eval()
    seeds = evaluation_seeds(seed, trials)
    scores: list[float] = []
    progress: list[float] = []
    for arena_seed in seeds:
        positions = _run(name, model, arena_seed, seconds, greedy)
        scores.append(cycles_per_metre(positions))
        progress.append(_ground_progress(positions))
        if on_trial is not None:
            on_trial(len(scores) - 1, scores[-1])
    return EvalResult(name=name, trials=scores, arena_seeds=seeds, progress=progress)


def _check_counts(trials: int, seconds: float) -> None:
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    if not seconds > 0:
        raise ValueError(f"seconds must be positive, got {seconds}")


def _run(
    name: str, model: ActorCritic | None, arena_seed: int, seconds: float, greedy: bool
) -> np.ndarray:
    if name == COMPLIANT:
        return _compliant_positions(arena_seed, seconds)
    return policy_positions(model, arena_seed, seconds, greedy)


def _one_trial(job: tuple[str, int, float, bool]) -> tuple[float, float]:
    """Worker-process entry: (cycles/m, metres) of one controller in one arena."""
    policy, arena_seed, seconds, greedy = job
    import torch

    torch.set_num_threads(1)
    name, model = _load(policy)
    if model is not None:
        model.eval()
    positions = _run(name, model, arena_seed, seconds, greedy)
    return cycles_per_metre(positions), _ground_progress(positions)


def evaluate_many(
    policies: list[str | Path],
    trials: int = 15,
    seed: int = 0,
    greedy: bool = True,
    seconds: float = 15.0,
    workers: int = 1,
    names: list[str] | None = None,
    on_trial: Callable[[int, float], None] | None = None,
) -> list[EvalResult]:
    """:func:`evaluate` for several controllers ("compliant", "open-loop" or checkpoint paths)
    on the same arenas, the (controller, arena) runs spread over ``workers`` processes. Each
    run depends only on its arena seed, so the scores equal :func:`evaluate`'s. ``on_trial(job,
    cycles_per_m)`` after each run, in job order (controller-major)."""
    _check_counts(trials, seconds)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    labels = names or [_load(p)[0] for p in policies]  # also fails early on a bad checkpoint
    seeds = evaluation_seeds(seed, trials)
    jobs = [(str(p), s, float(seconds), greedy) for p in policies for s in seeds]
    outcomes = []
    for outcome in pool_imap(_one_trial, jobs, workers):
        outcomes.append(outcome)
        if on_trial is not None:
            on_trial(len(outcomes) - 1, outcome[0])
    results = []
    for k, label in enumerate(labels):
        chunk = outcomes[k * trials : (k + 1) * trials]
        results.append(
            EvalResult(
                name=label,
                trials=[c[0] for c in chunk],
                arena_seeds=list(seeds),
                progress=[c[1] for c in chunk],
            )
        )
    return results


def plot_results(results: list[EvalResult], out: Path | str, title: str | None = None) -> None:
    """The paper's Figure 4 as a PNG: one bar per trial and controller, then each controller's
    mean with its standard deviation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = max(len(r.trials) for r in results)
    width = 0.8 / len(results)
    fig, (ax_trials, ax_mean) = plt.subplots(
        1, 2, figsize=(10, 3.6), gridspec_kw={"width_ratios": [4, 1]}
    )
    for k, result in enumerate(results):
        x = np.arange(len(result.trials)) + k * width
        values = np.nan_to_num(np.array(result.trials, dtype=float), nan=0.0)
        ax_trials.bar(x, values, width=width, label=result.name)
        ax_mean.bar(
            [k],
            [result.mean],
            yerr=[math.sqrt(max(result.variance, 0.0))],
            capsize=4,
            label=result.name,
        )
    ax_trials.set_xticks(np.arange(n) + 0.4 - width / 2, [str(i + 1) for i in range(n)])
    ax_trials.set_xlabel("trial")
    ax_trials.set_ylabel("cycles per metre (lower is better)")
    ax_trials.legend()
    ax_mean.set_xticks(
        range(len(results)), [r.name.replace(" (", "\n(") for r in results], fontsize=8
    )
    ax_mean.set_title("mean ± std")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
