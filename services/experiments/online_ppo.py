"""``seasnake experiment online --algorithm ppo``: the windows' PPO from a finished paper run's
offline policy (or from scratch), in one process, scored on set A and on held-out set B.

The algorithm is ``services/learner/ppo_windows.py`` (its docstring says why each choice);
this module decides only the start, the budget and the scores. Unlike ``--algorithm a3c``
(``online.py``: the robot's shape, body + 6 window workers over the bus, a recorder growing the
database) the rollouts are whole simulated snakes in a pool of worker processes, so that the
machine's cores go to physics.

Stages (resumable, skipped when their output exists, timed in ``stages.json``):

1. ``training``    ``ppo_windows.train`` into ``OUT/ppo`` from the run's offline checkpoint
   (``start="offline"``) or from a fresh network (``start="scratch"``, the same spec);
   an interrupted stage resumes from ``OUT/ppo``'s newest checkpoint. ``best.pt`` is chosen on
   the development pool's validation arrays (``ppo_windows.VALIDATION_SEED``), never on an
   evaluation set;
2. ``evaluation``  ``best.pt`` on each of the run's evaluation sets, greedy and sampled, paired
   against the run's own offline, compliant and open-loop scores on the same arrays.

Then ``OUT/online-ppo.json`` (every number), ``OUT/online-ppo.png`` (the curves: validation,
value loss, entropy, clipped fraction, KL) and the same curves as TensorBoard scalars in
``OUT/tensorboard``.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

from seasnake.common.interrupts import sigterm_as_interrupt
from seasnake.services.experiments import plots
from seasnake.services.experiments.online import offline_checkpoint
from seasnake.services.experiments.settings import PaperSettings
from seasnake.services.experiments.stages import (
    StageRunner,
    bind_source,
    read_json,
    sha256_of,
    write_json,
)
from seasnake.services.learner.ppo_windows import PPOSettings

#: progress.jsonl column -> TensorBoard tag
CURVES: dict[str, str] = {
    "validation_mean": "validation/greedy_cycles_per_m",
    "validation_sampled_mean": "validation/sampled_cycles_per_m",
    "train_cycles_per_m": "train/median_cycles_per_m",
    "mean_reward": "train/mean_reward",
    "value_loss": "loss/value",
    "explained_variance": "loss/explained_variance",
    "entropy": "policy/entropy",
    "clipped": "policy/clipped_fraction",
    "kl": "policy/kl",
    "grad_clipped": "policy/grad_clipped_fraction",
}


def _sets(settings: PaperSettings) -> dict[str, tuple[int, int, float]]:
    """The paper run's evaluation sets: name -> (seed, arrays, seconds)."""
    return {
        "set_a": (settings.eval_seed, settings.eval_trials, settings.eval_seconds),
        "set_b": (settings.heldout_seed, settings.eval_trials, settings.eval_seconds),
    }


def run_online_ppo(
    run: Path,
    out: Path,
    ppo: PPOSettings | None = None,
    *,
    start: Literal["offline", "scratch"] = "offline",
    workers: int | None = None,
    echo: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Train from the run's offline policy (or from scratch) and score; returns (and writes)
    the document. ``out`` resumes only with the same run, start and PPO settings (its
    ``source.json``): a different seed or learning rate would otherwise go on silently from
    another run's checkpoints."""
    ppo = ppo if ppo is not None else PPOSettings()
    if ppo.iterations < ppo.validate_every:
        raise ValueError(
            f"{ppo.iterations} iterations: at least {ppo.validate_every} are needed, since the "
            "policy scored is the one chosen on validation (every validate_every iterations)"
        )
    run, out = run.resolve(), out.resolve()
    for needed in ("settings.json", "calibration.json", "evaluation.json"):
        if not (run / needed).is_file():
            raise FileNotFoundError(f"{run / needed}: run `seasnake experiment paper` first")
    settings = PaperSettings.model_validate(read_json(run / "settings.json"))
    offline = offline_checkpoint(run)
    out.mkdir(parents=True, exist_ok=True)
    bind_source(
        out,
        {
            "run": str(run),
            "offline_checkpoint_sha256": sha256_of(offline),
            "start": start,
            "ppo": json.loads(ppo.model_dump_json(exclude={"iterations", "workers"})),
        },
    )
    runner = StageRunner(out, echo)
    with sigterm_as_interrupt():
        runner.run(
            "training", out / "training.json", lambda: _train(offline, start, ppo, out, echo)
        )
        runner.run(
            "evaluation", out / "evaluation.json",
            lambda: _evaluate(run, settings, out, workers or settings.workers, echo),
        )  # fmt: skip
    rows = _progress(out)
    document = {
        "run": str(run),
        "offline_checkpoint": str(offline),
        "algorithm": "ppo",
        "start": start,
        "ppo": read_json(out / "training.json")["settings"],
        "training": read_json(out / "training.json"),
        "sets": read_json(out / "evaluation.json"),
        "stages": read_json(out / "stages.json"),
    }
    write_json(out / "online-ppo.json", document)
    plots.ppo_curves_figure(rows, out / "online-ppo.png")
    write_tensorboard(rows, out / "tensorboard")
    return document


def _progress(out: Path) -> list[dict[str, Any]]:
    path = out / "ppo" / "progress.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _train(
    offline: Path,
    start: Literal["offline", "scratch"],
    ppo: PPOSettings,
    out: Path,
    echo: Callable[[str], None],
) -> None:
    from seasnake.common.checkpoints import load_policy
    from seasnake.common.model import ActorCritic
    from seasnake.services.learner.ppo_windows import train

    model: ActorCritic | None = None  # scratch: train's own fresh window policy
    if start == "offline":
        loaded = load_policy(offline)
        if not isinstance(loaded, ActorCritic):
            raise ValueError(f"{offline}: not a window policy")
        model = loaded
    train(ppo, out / "ppo", model, log=lambda line: echo("  " + line))
    best = _counters(out / "ppo" / "best.pt")
    write_json(
        out / "training.json",
        {
            "settings": json.loads(ppo.model_dump_json()),
            "iterations": ppo.iterations,
            "episodes": ppo.iterations * ppo.episodes_per_iteration,
            "best_checkpoint": str(out / "ppo" / "best.pt"),
            "best_iteration": best.get("best_iteration"),
            "best_validation": best.get("best_validation"),
        },
    )


def _counters(path: Path) -> dict[str, Any]:
    """The counters a PPO checkpoint carries (which iteration, which validation score)."""
    from seasnake.common.checkpoints import load_checkpoint

    return dict(load_checkpoint(path).get("counters") or {})


def score_against(
    policy: Path,
    *,
    seed: int,
    trials: int,
    seconds: float,
    workers: int,
    greedy: bool,
    baselines: dict[str, list[float | None] | None],
) -> dict[str, Any]:
    """One policy on one evaluation set in one mode: its arrays, its summary, and a paired
    comparison with each baseline scored on as many arrays (the others are left out)."""
    from seasnake.common.comparison import paired, summary
    from seasnake.common.evaluation import evaluate_many

    (result,) = evaluate_many(
        [policy], trials=trials, seed=seed, seconds=seconds, workers=workers, greedy=greedy
    )
    return {
        "arena_seeds": result.arena_seeds,
        "policy": summary(result.trials),
        "vs": {
            label: paired(result.trials, scores)
            for label, scores in baselines.items()
            if scores is not None and len(scores) == len(result.trials)
        },
    }


def _evaluate(
    run: Path, settings: PaperSettings, out: Path, workers: int, echo: Callable[[str], None]
) -> None:
    best = out / "ppo" / "best.pt"
    calibration = read_json(run / "calibration.json")["sets"]
    offline_sets = read_json(run / "evaluation.json")["sets"]
    document: dict[str, Any] = {}
    for name, (seed, trials, seconds) in _sets(settings).items():
        entry: dict[str, Any] = {"seed": seed, "seconds": seconds}
        for mode, greedy in (("greedy", True), ("sampled", False)):
            baselines = {
                "compliant": calibration.get(name, {}).get("compliant"),
                "open_loop": calibration.get(name, {}).get("open_loop"),
                "offline": offline_sets.get(name, {}).get(
                    "learned" if greedy else "learned_sampled"
                ),
            }
            scored = score_against(
                best, seed=seed, trials=trials, seconds=seconds, workers=workers, greedy=greedy,
                baselines={k: None if v is None else v["trials"] for k, v in baselines.items()},
            )  # fmt: skip
            entry["arena_seeds"] = scored["arena_seeds"]
            entry[mode] = scored["policy"]
            for label, comparison in scored["vs"].items():
                entry[f"{mode}_vs_{label}"] = comparison
            mean = entry[mode]["mean"]
            shown = "no finite score" if mean is None else f"{mean:.2f} cycles/m"
            echo(f"  {name} {mode}: {shown} over {trials} arrays")
        for source in (calibration.get(name, {}), offline_sets.get(name, {})):
            seeds = source.get("arena_seeds")
            if seeds is not None and seeds != entry["arena_seeds"]:
                raise RuntimeError(f"{name}: the run's scores are not on the same arrays")
        document[name] = entry
    write_json(out / "evaluation.json", document)


def write_tensorboard(rows: list[dict[str, Any]], directory: Path) -> None:
    """The curves of ``progress.jsonl`` as TensorBoard scalars, one step per iteration."""
    from torch.utils.tensorboard import SummaryWriter

    shutil.rmtree(directory, ignore_errors=True)  # derived from progress.jsonl: drawn afresh
    writer = SummaryWriter(log_dir=str(directory))
    try:
        for row in rows:
            for column, tag in CURVES.items():
                value = row.get(column)
                if isinstance(value, int | float):
                    writer.add_scalar(tag, value, row["iteration"])
    finally:
        writer.close()
