"""The ablations a reader of the paper asks for first, on a finished ``experiment paper`` run.

Which data does the window policy need, and does the loss matter? Each variant trains the six
window workers through the real service exactly as the paper's training stage does, on the
run's own databases, for the same number of episodes per worker (a count, not a wall-clock,
so that a loaded machine changes how long a variant takes, not what it learns), and is scored
on the run's evaluation set A against the compliant controller's scores the run's calibration
stage already measured on the same arrays. Set B stays held out: nothing here looks at it.

The variants are fixed here, before any of them is run:

- ``both``: hardware and simulated trials, the bounded offline loss (the run's own setup);
- ``hardware-only`` and ``sim-only``: one database each;
- ``both-paper-loss``: both databases, the paper's Eq. 9 on logged actions (``a3c``).

Each variant is a resumable stage (``<out>/<variant>/ablation.json``), so an interrupted
sweep continues where it stopped.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from seasnake.common.interrupts import sigterm_as_interrupt
from seasnake.services.experiments import plots
from seasnake.services.experiments.settings import PaperSettings
from seasnake.services.experiments.stages import (
    StageRunner,
    bind_source,
    read_json,
    sha256_of,
    write_json,
)

#: name -> (databases of the run's ``db/`` folder, environment of every worker)
VARIANTS: dict[str, tuple[tuple[str, ...], dict[str, str]]] = {
    "both": (("hardware", "sim"), {}),
    "hardware-only": (("hardware",), {}),
    "sim-only": (("sim",), {}),
    "both-paper-loss": (("hardware", "sim"), {"SEASNAKE_OFFLINE_POLICY_LOSS": "a3c"}),
    # the training signal before it was made sound: Eq. 11 from the episode's start, and the
    # released code's label tracker (the critic's inputs stay standardised)
    "both-old-signal": (
        ("hardware", "sim"),
        {"SEASNAKE_REWARD": "squared", "SEASNAKE_LABELS": "tracker"},
    ),
}


def run_ablations(
    run: Path,
    out: Path,
    *,
    variants: list[str] | None = None,
    episodes_per_worker: int = 10_000,
    budget_s: float = 3600.0,
    echo: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Train and score each variant; returns (and writes) ``<out>/ablations.json``."""
    names = list(VARIANTS) if variants is None else variants
    unknown = sorted(set(names) - set(VARIANTS))
    if unknown:
        raise ValueError(f"unknown variant(s) {unknown}; expected some of {list(VARIANTS)}")
    run, out = run.resolve(), out.resolve()
    for needed in ("settings.json", "calibration.json", "db/hardware.mcap", "db/sim.mcap"):
        if not (run / needed).is_file():
            raise FileNotFoundError(f"{run / needed}: run `seasnake experiment paper` first")
    settings = PaperSettings.model_validate(read_json(run / "settings.json"))
    out.mkdir(parents=True, exist_ok=True)
    bind_source(
        out,
        {
            "run": str(run),
            "hardware_db_sha256": sha256_of(run / "db" / "hardware.mcap"),
            "sim_db_sha256": sha256_of(run / "db" / "sim.mcap"),
            "episodes_per_worker": episodes_per_worker,
        },
    )
    runner = StageRunner(out, echo)
    with sigterm_as_interrupt():
        for name in names:
            runner.run(
                name,
                out / name / "ablation.json",
                lambda name=name: _variant(
                    name, run, out / name, settings, episodes_per_worker, budget_s, echo
                ),
            )
    compliant = read_json(run / "calibration.json")["sets"]["set_a"]["compliant"]
    document = {
        "run": str(run),
        "episodes_per_worker": episodes_per_worker,
        "set_a": {"seed": settings.eval_seed, "trials": settings.eval_trials},
        "compliant": compliant,
        "variants": {n: read_json(out / n / "ablation.json") for n in names},
        "stages": read_json(out / "stages.json"),
    }
    write_json(out / "ablations.json", document)
    plots.ablations_figure(document, out / "ablations.png")
    return document


def _variant(
    name: str,
    run: Path,
    out: Path,
    settings: PaperSettings,
    episodes_per_worker: int,
    budget_s: float,
    echo: Callable[[str], None],
) -> None:
    from seasnake.common import comparison
    from seasnake.common.evaluation import evaluate_many
    from seasnake.common.progress import Progress, format_number
    from seasnake.services.experiments.training import TrainingPlan, run_training

    databases, extra_env = VARIANTS[name]
    plan = TrainingPlan(
        ingest=[run / "db" / f"{db}.mcap" for db in databases],
        windows=settings.windows,
        episodes_per_worker=episodes_per_worker,
        budget_s=budget_s,
        lr=settings.lr,
        checkpoint_every=settings.checkpoint_every,
        extra_env=extra_env,
    )
    summary = run_training(plan, out / "training", echo=echo)
    final = Path(summary["final_checkpoint"])
    with Progress(f"  {name}: set A", settings.eval_trials, "trial", echo=echo) as bar:
        (learned,) = evaluate_many(
            [final],
            trials=settings.eval_trials,
            seed=settings.eval_seed,
            seconds=settings.eval_seconds,
            workers=settings.workers,
            on_trial=lambda _i, score: bar.advance(format_number(score, "cycles/m")),
        )
    compliant = read_json(run / "calibration.json")["sets"]["set_a"]["compliant"]
    scores = comparison.summary(learned.trials)
    result = {
        "databases": list(databases),
        "worker_env": extra_env,
        "stop_reason": summary["stop_reason"],
        "train_s": summary["train_s"],
        "updates": summary["updates"],
        "episodes_by_worker": summary["episodes_by_worker"],
        "checkpoint": str(final),
        "learned": scores,
        "verdict": comparison.verdict(learned.trials, compliant["trials"]),
    }
    gain = comparison.fewer_or_more(result["verdict"]["gain"])
    echo(
        f"  {name}: learned {scores['mean']:.2f} vs compliant {compliant['mean']:.2f} "
        f"({gain} cycles/m), {summary['updates']} updates"
    )
    write_json(out / "ablation.json", result)
