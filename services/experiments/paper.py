"""``seasnake experiment paper``: Sartoretti et al. (ICRA 2018) regenerated through the service.

Stages (each resumable, skipped when its output exists, timed in ``stages.json``):

1. ``hardware``  the shipped hardware trial database and the paper's Figure 4 drawn from it
   (compliant against learned-policy robot logs, the project's score);
2. ``sim-db``    the simulated database: compliant trials in randomized peg arrays with the
   paper's randomization (``common.sim_trials``);
3. ``calibration`` before any training: the compliant controller and the open-loop gait (every
   window choosing "no change") on the validation set and both evaluation sets, the compliant
   scores and torques beside the robot's compliant logs. This freezes the comparison: the arrays,
   the simulator and the compliant / open-loop scores are fixed here;
4. ``training``  learner + replay (hardware + simulated databases) + one ``offline`` worker per
   window, through ``seasnake up``, until the paper's 50,000 episodes per worker or the budget;
5. ``curves``    losses and entropy from the learner's TensorBoard scalars, the policy's score on
   the fixed validation arrays at every checkpoint (PNG, JSON and TensorBoard);
6. ``evaluation`` the final checkpoint against the compliant controller on set A and on the
   held-out set B (Figure 4 for each: per-trial bars, mean, variance).

``results.json`` gathers every number; each figure is a PNG beside it.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from seasnake.common.comparison import describe, paired, summary, verdict
from seasnake.common.interrupts import sigterm_as_interrupt
from seasnake.common.process_pool import pool_imap
from seasnake.common.progress import Progress, format_number
from seasnake.services.experiments import plots
from seasnake.services.experiments.plots import LATERAL
from seasnake.services.experiments.settings import PaperSettings
from seasnake.services.experiments.stages import StageRunner, read_json, write_json


def _percentiles(values: np.ndarray) -> dict[str, float]:
    p50, p90, p99 = np.percentile(np.abs(values), [50, 90, 99])
    return {"p50": float(p50), "p90": float(p90), "p99": float(p99)}


# ---------------------------------------------------------------------------------------------
# the pipeline: every stage in order, then the results document


def run_paper(settings: PaperSettings, echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Every stage in order; returns (and writes) ``results.json``. SIGTERM stops it as Ctrl-C
    does: the running stage's pools and services are stopped, finished stages are kept."""
    with sigterm_as_interrupt():
        return _run_stages(settings, echo)


def _run_stages(settings: PaperSettings, echo: Callable[[str], None]) -> dict[str, Any]:
    out = settings.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "settings.json", json.loads(settings.model_dump_json()))
    runner = StageRunner(out, echo)
    runner.run("hardware", out / "hardware.json", lambda: hardware_stage(settings, out))
    runner.run("sim-db", out / "db" / "sim.json", lambda: sim_db_stage(settings, out, echo))
    runner.run(
        "calibration", out / "calibration.json", lambda: calibration_stage(settings, out, echo)
    )
    runner.run("training", out / "training.json", lambda: training_stage(settings, out, echo))
    runner.run("curves", out / "curves.json", lambda: curves_stage(settings, out, echo))
    runner.run("evaluation", out / "evaluation.json", lambda: evaluation_stage(settings, out, echo))
    results = {
        "settings": read_json(out / "settings.json"),
        "stages": read_json(out / "stages.json"),
        "hardware": read_json(out / "hardware.json"),
        "sim_db": read_json(out / "db" / "sim.json"),
        "calibration": read_json(out / "calibration.json"),
        "training": _training_brief(read_json(out / "training.json")),
        "validation": read_json(out / "curves.json")["validation"],
        "evaluation": read_json(out / "evaluation.json"),
        "figures": sorted(p.name for p in out.glob("*.png")),
    }
    write_json(out / "results.json", results)
    from seasnake.services.experiments.report import markdown

    (out / "report.md").write_text(markdown(read_json(out / "results.json")))
    return results


def _training_brief(training: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in training.items() if k != "checkpoints"} | {
        "checkpoints": len(training.get("checkpoints", []))
    }


# ---------------------------------------------------------------------------------------------
# hardware


def hardware_stage(settings: PaperSettings, out: Path) -> None:
    """Copy the hardware database next to the results; score and draw its Figure 4."""
    from seasnake.common.evaluation import EvalResult, plot_results
    from seasnake.common.trial_db import read_trials
    from seasnake.common.window_mdp import cycles_per_metre
    from seasnake.deploy import TRIAL_DB

    source = settings.hardware_db or TRIAL_DB
    target = out / "db" / "hardware.mcap"
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, target)
    by_controller: dict[str, list[tuple[str, float]]] = {}
    torques: list[np.ndarray] = []
    for trial in read_trials(target):
        score = cycles_per_metre(trial.position)
        by_controller.setdefault(trial.controller, []).append((trial.name, score))
        if trial.controller == "compliant":
            torques.append(np.asarray(trial.tau_ext)[:, LATERAL].ravel())
    document: dict[str, Any] = {"source": str(source)}
    results = []
    for controller, rows in sorted(by_controller.items()):
        stats = summary([s for _, s in rows])
        document[controller] = {"names": [n for n, _ in rows], **stats}
        results.append(EvalResult(name=f"{controller} (robot)", trials=[s for _, s in rows]))
    compliant = document.get("compliant", {}).get("mean")
    learned = document.get("learned", {}).get("mean")
    if compliant and learned:
        document["learned_gain"] = 1.0 - learned / compliant
    document["paper"] = {
        "compliant": {"mean": 4.28, "variance": 1.54},
        "learned": {"mean": 3.27, "variance": 0.65},
        "note": "15 hardware trials each in the paper; the public logs are a subset",
    }
    if torques:
        document["compliant_lateral_torque"] = _percentiles(np.concatenate(torques))
    plot_results(
        results, out / "fig4-hardware.png", title="robot logs: cycles per metre (lower is better)"
    )
    write_json(out / "hardware.json", document)


# ---------------------------------------------------------------------------------------------
# simulated database


class _TimeBoxOver(Exception):
    """The simulated database's time box ran out (what finished is kept)."""


def _trial_index(name: str) -> int | None:
    """``sim-SEED-INDEX`` -> INDEX (the generator's trial names)."""
    head, _, tail = name.rpartition("-")
    return int(tail) if head.startswith("sim-") and tail.isdigit() else None


def sim_db_stage(settings: PaperSettings, out: Path, echo: Callable[[str], None]) -> None:
    """Generate the simulated trials; resumable (an interrupted run's trials are kept in
    ``sim.partial.mcap`` and only the missing ones are made) and time-boxed by
    ``sim_max_s`` (then the database holds what finished, and ``sim.json`` says so)."""
    import time

    from seasnake.common.sim_trials import generate_trials, parts_dir
    from seasnake.common.trial_db import TrialWriter, read_trials, trial_infos

    target = out / "db" / "sim.mcap"
    partial = target.with_name("sim.partial.mcap")
    more = target.with_name("sim.more.mcap")
    _append_trials(partial, more)  # an interrupted run's finished trials are kept
    _recover_parts(partial, [parts_dir(partial), parts_dir(more)])
    done = set()
    if partial.is_file():
        done = {_trial_index(i["name"]) for i in trial_infos(partial)} - {None}
    todo = [i for i in range(settings.sim_trials) if i not in done]
    spent = _read_spent(out)
    echo(f"  simulated trials: {len(done)} kept, {len(todo)} to make")
    started = time.monotonic()
    bar = Progress("  simulated trials", len(todo), "trial", echo=echo)

    def progress(index: int, trial: object) -> None:
        bar.advance(trial.name)  # type: ignore[attr-defined]
        _write_spent(out, spent + time.monotonic() - started)
        if (
            settings.sim_max_s is not None
            and spent + time.monotonic() - started > settings.sim_max_s
        ):
            raise _TimeBoxOver

    boxed = False
    if todo:
        try:
            with bar:
                generate_trials(
                    settings.sim_trials, settings.sim_seconds, settings.workers,
                    settings.sim_seed, more, on_trial=progress, indices=todo,
                )  # fmt: skip
        except _TimeBoxOver:
            boxed = True
        _append_trials(partial, more)
    infos = trial_infos(partial)
    names = sorted(i["name"] for i in infos)
    if not boxed and len(names) < settings.sim_trials:
        raise RuntimeError(f"generated {len(names)} of {settings.sim_trials} trials")
    with TrialWriter(target) as writer:  # in index order, whatever order they finished in
        for trial in sorted(read_trials(partial), key=lambda t: _trial_index(t.name) or 0):
            writer.add(trial)
    partial.unlink()
    write_json(
        out / "db" / "sim.json",
        {
            "trials": len(names),
            "trials_planned": settings.sim_trials,
            "time_boxed": boxed,
            "time_box_s": settings.sim_max_s,
            "generation_s": _read_spent(out),
            "seconds": settings.sim_seconds,
            "seed": settings.sim_seed,
            "steps": int(sum(i["steps"] for i in infos)),
            "randomization": "per trial, the amplitude and frequency terms of diag M, B, K "
            "(6 numbers) from U[0.5, 5], shared by all windows; tauD the robot's",
        },
    )


def _append_trials(into: Path, source: Path) -> None:
    """``into`` := its trials + ``source``'s (``source`` removed)."""
    from seasnake.common.trial_db import merge_trials

    merge_trials(into, [source])
    source.unlink(missing_ok=True)


def _recover_parts(into: Path, folders: list[Path]) -> None:
    """Trials a killed generator left as one-trial databases (its parts folders) go into
    ``into`` unless it has them already (a torn part is passed over: that trial is made
    again)."""
    from seasnake.common.trial_db import merge_trials

    parts = [p for folder in folders if folder.is_dir() for p in sorted(folder.glob("*.mcap"))]
    if not parts:
        return
    merge_trials(into, parts, skip_torn=True)
    for folder in folders:
        shutil.rmtree(folder, ignore_errors=True)


def _read_spent(out: Path) -> float:
    path = out / "db" / "sim.progress.json"
    return float(read_json(path)["seconds"]) if path.is_file() else 0.0


def _write_spent(out: Path, seconds: float) -> None:
    write_json(out / "db" / "sim.progress.json", {"seconds": seconds})


# ---------------------------------------------------------------------------------------------
# calibration


def _compliant_with_torques(job: tuple[int, float]) -> tuple[float, float, np.ndarray]:
    """Worker entry: the robot-gain compliant run of an arena: (cycles/m, metres, lateral tau)."""
    from seasnake.common.sim_trials import run_compliant_trial
    from seasnake.common.window_mdp import cycles_per_metre

    arena_seed, seconds = job
    trial = run_compliant_trial(arena_seed, seconds, randomize_gains=False)
    delta = trial.position[-1, [0, 2]] - trial.position[0, [0, 2]]
    lateral = np.asarray(trial.tau_ext)[:, LATERAL].astype(np.float32).ravel()
    return cycles_per_metre(trial.position), float(math.hypot(*delta)), lateral


def _eval_sets(settings: PaperSettings) -> dict[str, tuple[int, int, float]]:
    """name -> (seed, trials, seconds) of every fixed array set."""
    return {
        "validation": (
            settings.validation_seed, settings.validation_trials, settings.validation_seconds
        ),
        "set_a": (settings.eval_seed, settings.eval_trials, settings.eval_seconds),
        "set_b": (settings.heldout_seed, settings.eval_trials, settings.eval_seconds),
    }  # fmt: skip


def calibration_stage(settings: PaperSettings, out: Path, echo: Callable[[str], None]) -> None:
    from seasnake.common.evaluation import OPEN_LOOP, evaluate_many, evaluation_seeds

    document: dict[str, Any] = {"sets": {}}
    lateral_sim: list[np.ndarray] = []
    for name, (seed, trials, seconds) in _eval_sets(settings).items():
        seeds = evaluation_seeds(seed, trials)
        compliant = []
        jobs = [(s, seconds) for s in seeds]
        with Progress(f"  {name}: compliant", trials, "trial", echo=echo) as bar:
            for outcome in pool_imap(_compliant_with_torques, jobs, settings.workers):
                compliant.append(outcome)
                bar.advance(format_number(outcome[0], "cycles/m"))
        if name == "set_a":
            lateral_sim = [c[2] for c in compliant]
        entry: dict[str, Any] = {
            "seed": seed,
            "seconds": seconds,
            "arena_seeds": seeds,
            "compliant": {
                **summary([c[0] for c in compliant]),
                "progress": [c[1] for c in compliant],
            },
            "open_loop": None,
        }
        c_mean = entry["compliant"]["mean"]
        shown = f"  {name}: compliant {c_mean:.2f}"
        if name in settings.open_loop_sets:
            with Progress(f"  {name}: open loop", trials, "trial", echo=echo) as bar:
                (open_loop,) = evaluate_many(
                    [OPEN_LOOP], trials=trials, seed=seed, seconds=seconds,
                    workers=settings.workers,
                    on_trial=lambda _i, score: bar.advance(format_number(score, "cycles/m")),
                )  # fmt: skip
            entry["open_loop"] = {**summary(open_loop.trials), "progress": open_loop.progress}
            o_mean = entry["open_loop"]["mean"]
            if c_mean and o_mean:
                entry["open_loop_gain"] = 1.0 - o_mean / c_mean
            shown += f", open loop {o_mean:.2f}"
        document["sets"][name] = entry
        echo(shown + " cycles/m")
    hardware = read_json(out / "hardware.json")
    document["hardware_compliant"] = {
        k: hardware["compliant"][k] for k in ("trials", "mean", "variance")
    } | {"lateral_torque": hardware.get("compliant_lateral_torque")}
    document["sim_compliant_lateral_torque"] = _percentiles(np.concatenate(lateral_sim))
    plots.calibration_figure(
        document, out / "calibration.png", out / "db" / "hardware.mcap", lateral_sim
    )
    write_json(out / "calibration.json", document)


# ---------------------------------------------------------------------------------------------
# training, curves, evaluation


def training_stage(settings: PaperSettings, out: Path, echo: Callable[[str], None]) -> None:
    from seasnake.services.experiments.training import TrainingPlan, run_training

    plan = TrainingPlan(
        ingest=[out / "db" / "hardware.mcap", out / "db" / "sim.mcap"],
        windows=settings.windows,
        episodes_per_worker=settings.episodes_per_worker,
        budget_s=settings.budget_s,
        lr=settings.lr,
        checkpoint_every=settings.checkpoint_every,
        extra_env={}
        if settings.train_source is None
        else {"SEASNAKE_TRIAL_SOURCE": settings.train_source},
    )
    summary = run_training(plan, out / "training", echo=echo)
    write_json(out / "training.json", summary)


def _scalars(tensorboard_dir: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(tensorboard_dir), size_guidance={"scalars": 0})
    accumulator.Reload()
    tags = accumulator.Tags().get("scalars", [])
    return {tag: [(e.step, e.value) for e in accumulator.Scalars(tag)] for tag in tags}


def _checkpoint_version(path: Path) -> int:
    return int(path.stem.rsplit("-", 1)[-1])


def _spread(paths: list[Path], most: int) -> list[Path]:
    """At most ``most`` of ``paths``, evenly spaced, always with the last."""
    if len(paths) <= most:
        return paths
    picks = np.unique(np.linspace(0, len(paths) - 1, most).round().astype(int))
    return [paths[i] for i in picks]


def curves_stage(settings: PaperSettings, out: Path, echo: Callable[[str], None]) -> None:
    from seasnake.common.evaluation import evaluate_many

    training = read_json(out / "training.json")
    calibration = read_json(out / "calibration.json")
    checkpoints = sorted(
        (Path(p) for p in training["checkpoints"] if Path(p).is_file()), key=_checkpoint_version
    )
    chosen = _spread(checkpoints, settings.max_validation_points)
    seed, trials, seconds = _eval_sets(settings)["validation"]
    echo(f"  validation: {len(chosen)} checkpoints x {trials} arrays")
    with Progress("  validation", len(chosen) * trials, "run", echo=echo) as bar:
        results = evaluate_many(
            chosen, trials=trials, seed=seed, seconds=seconds, workers=settings.workers,
            on_trial=lambda job, score: bar.advance(
                f"v{_checkpoint_version(chosen[job // trials])} "
                f"{format_number(score, 'cycles/m')}"
            ),
        )  # fmt: skip
    points = [
        {"version": _checkpoint_version(p), "checkpoint": str(p), **summary(r.trials)}
        for p, r in zip(chosen, results, strict=True)
    ]
    tensorboard_dir = out / "training" / "tensorboard"
    scalars = _scalars(tensorboard_dir) if tensorboard_dir.is_dir() else {}
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(tensorboard_dir / "validation"))
    for point in points:
        if point["mean"] is not None:
            writer.add_scalar("validation/cycles_per_m", point["mean"], point["version"])
    writer.close()
    reference = calibration["sets"]["validation"]
    document = {
        "validation": {
            "seed": seed,
            "trials": trials,
            "seconds": seconds,
            "points": points,
            "compliant": reference["compliant"]["mean"],
            "open_loop": (reference["open_loop"] or {}).get("mean"),
        },
        "scalars": {
            tag: scalars[tag]
            for tag in (
                "loss/policy",
                "loss/value",
                "loss/entropy",
                "learner/grad_norm",
                "learner/updates_per_s",
            )
            if tag in scalars
        },
    }
    plots.curves_figure(document, out / "curves.png")
    write_json(out / "curves.json", document)


def evaluation_stage(settings: PaperSettings, out: Path, echo: Callable[[str], None]) -> None:
    from seasnake.common.evaluation import EvalResult, evaluate_many, plot_results

    training = read_json(out / "training.json")
    calibration = read_json(out / "calibration.json")
    final = Path(training["final_checkpoint"])
    document: dict[str, Any] = {"checkpoint": str(final), "sets": {}}
    for name in ("set_a", "set_b"):
        seed, trials, seconds = _eval_sets(settings)[name]
        scored = []
        for mode, label in ((True, "learned (greedy)"), (False, "learned (sampled)")):
            with Progress(f"  {name}: {label}", trials, "trial", echo=echo) as bar:
                (result,) = evaluate_many(
                    [final], trials=trials, seed=seed, seconds=seconds, greedy=mode,
                    workers=settings.workers,
                    on_trial=lambda _i, score: bar.advance(format_number(score, "cycles/m")),
                )  # fmt: skip
            scored.append(result)
        greedy, sampled = scored
        reference = calibration["sets"][name]
        entry = {
            "seed": seed,
            "seconds": seconds,
            "arena_seeds": greedy.arena_seeds,
            "learned": {**summary(greedy.trials), "progress": greedy.progress},
            "learned_sampled": {**summary(sampled.trials), "progress": sampled.progress},
            "compliant": reference["compliant"],
            "open_loop": reference["open_loop"],
        }
        compliant_trials = reference["compliant"]["trials"]
        entry["verdict"] = verdict(greedy.trials, compliant_trials)
        entry["verdict_sampled"] = verdict(sampled.trials, compliant_trials)
        if reference["open_loop"] is not None:
            entry["vs_open_loop"] = paired(greedy.trials, reference["open_loop"]["trials"])
        document["sets"][name] = entry
        results = [
            EvalResult(name="learned", trials=greedy.trials),
            EvalResult(name="learned (sampled)", trials=sampled.trials),
            EvalResult(name="compliant", trials=_floats(compliant_trials)),
        ]
        if reference["open_loop"] is not None:
            results.append(
                EvalResult(name="open loop", trials=_floats(reference["open_loop"]["trials"]))
            )
        label = f"A (seed {seed})" if name == "set_a" else f"B, held out (seed {seed})"
        plot_results(results, out / f"fig4-{name.replace('_', '-')}.png",
                     title=f"simulation, evaluation set {label}: cycles per metre")  # fmt: skip
        learned_stats = entry["learned"]
        echo(
            f"  {name}: learned mean {learned_stats['mean']:.2f} median "
            f"{learned_stats['median']:.2f} (var {learned_stats['variance']:.2f}); compliant "
            f"{entry['compliant']['mean']:.2f} (var {entry['compliant']['variance']:.2f})"
        )
        echo("    " + describe("greedy", entry["verdict"], "compliant"))
        echo("    " + describe("sampled", entry["verdict_sampled"], "compliant"))
        if "vs_open_loop" in entry:
            echo("    " + describe("greedy", entry["vs_open_loop"], "open loop"))
    document["target_reached"] = all(s["verdict"]["target"] for s in document["sets"].values())
    write_json(out / "evaluation.json", document)


def _floats(values: list[float | None]) -> list[float]:
    return [math.nan if v is None else float(v) for v in values]
