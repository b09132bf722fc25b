"""Past the paper (its stated future work): online learning from the offline policy.

On a finished ``experiment paper`` run, the learner starts from the run's offline final
checkpoint and trains online, in simulation, with the paper's decentralized structure: one
``body`` (a simulated snake) whose 6 windows are ``window-N`` A3C workers learning on-policy from
their own rollouts, while the ``recorder`` runs the compliant controller and uploads its trials
to replay, so the trial database grows as the session goes (replay also ingests the run's
hardware and simulated databases, as in the paper's training). The session is the same
``seasnake up`` machinery the paper's training stage uses (``training.run_training``), for a
wall-clock budget. The final online checkpoint (and one mid-way) is then scored on the run's
evaluation set A, against the run's offline policy and compliant controller on the same arrays.
Set B stays held out: nothing here looks at it.

Stages (resumable, skipped when their output exists, timed in ``stages.json``):

1. ``start``       the offline checkpoint copied into ``training/checkpoints/`` (the learner
   resumes from the newest checkpoint there, so the session starts from the offline policy);
2. ``training``    the online session; every status row also carries replay's trial count.
   The budget counts from the first window gradient, and is extended (``run_training``'s
   ``until``, at most 600 s) until every window's gradient has been applied and the recorder's
   first trial is in replay, so a slow start on a loaded machine cannot leave either unshown;
3. ``evaluation``  the online checkpoints on set A.

That the session really started from the offline policy is checked, not assumed: the
learner's first status names the copied file as ``resumed_from``, its version is the offline
checkpoint's plus the updates this session applied (an exact count, so a late first look
changes nothing), and, when the first look comes before any online update, the weights the
learner serves equal the checkpoint's.

Arena seeds: the recorder records trial ``k`` in the arena of seed ``RECORDER_SEED + k``, with
``RECORDER_SEED = 2**31``. Every evaluation array's seed (``common.evaluation.evaluation_seeds``:
validation, set A, set B) and every trial of the simulated database (``sim_trials.trial_seed``)
is masked to 31 bits, so below ``2**31``: the recorder's arenas cannot be any evaluation array
(the compose file's default recorder seed 0 would only make this unlikely). The body's episodes
draw their arenas from its seeded generator below ``2**31 - 1`` (``SnakeWindows-v0``); a draw
equal to one of the run's ~30 evaluation seeds is not excluded, only improbable (about 1.4e-8
per episode).
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from seasnake.common.interrupts import sigterm_as_interrupt
from seasnake.services.experiments import plots
from seasnake.services.experiments.settings import OnlineSettings, PaperSettings
from seasnake.services.experiments.stages import (
    StageRunner,
    bind_source,
    read_json,
    sha256_of,
    write_json,
)
from seasnake.services.experiments.training import TrainingPlan, WorkerService, run_training

#: first arena seed of the recorder's trials: above every 31-bit evaluation seed
RECORDER_SEED = 2**31
WINDOWS = 6
STAGES = ["start", "training", "evaluation"]


def offline_checkpoint(run: Path) -> Path:
    """The checkpoint the run's ``evaluation.json`` scored (found in the run's own folder
    when the run was moved)."""
    recorded = Path(read_json(run / "evaluation.json")["checkpoint"])
    if recorded.is_file():
        return recorded
    moved = run / "training" / "checkpoints" / recorded.name
    if moved.is_file():
        return moved
    raise FileNotFoundError(f"{recorded}: the run's offline checkpoint is missing")


def online_plan(
    run: Path,
    settings: PaperSettings,
    *,
    budget_s: float,
    recorder_seconds: float,
    checkpoint_every: int,
    status_every_s: float,
    seed: int = 0,
) -> TrainingPlan:
    """The session: learner + replay (the run's databases) + body + window-0..5 + recorder."""
    windows = [WorkerService(source=f"window-{w}", name=f"window-{w}") for w in range(WINDOWS)]
    return TrainingPlan(
        ingest=[run / "db" / "hardware.mcap", run / "db" / "sim.mcap"],
        windows=[],  # no offline workers: the windows learn online
        services=[
            WorkerService(
                source="body", name="body", learns=False, options={"--seed": [str(seed)]}
            ),
            *windows,
            WorkerService(
                source="recorder",
                name="recorder",
                learns=False,
                options={
                    "--seconds": [str(recorder_seconds)],
                    "--seed": [str(RECORDER_SEED)],
                },
            ),
        ],
        budget_s=budget_s,
        lr=settings.lr,
        checkpoint_every=checkpoint_every,
        seed=seed,
        status_every_s=status_every_s,
    )


def run_online(
    run: Path, out: Path, *, echo: Callable[[str], None] = print, **options: Any
) -> dict[str, Any]:
    """Start from the run's offline policy, train online for ``budget_s``, score on set A;
    returns (and writes) ``<out>/online.json`` and ``<out>/online.png``. ``options``: the
    other fields of :class:`OnlineSettings` (``budget_s``, ``checkpoint_every``, ...)."""
    online = OnlineSettings(run=run, out=out, **options)
    run, out = online.run.resolve(), online.out.resolve()
    for needed in (
        "settings.json", "calibration.json", "evaluation.json", "db/hardware.mcap", "db/sim.mcap",
    ):  # fmt: skip
        if not (run / needed).is_file():
            raise FileNotFoundError(f"{run / needed}: run `seasnake experiment paper` first")
    settings = PaperSettings.model_validate(read_json(run / "settings.json"))
    if online.workers is not None:
        settings = settings.model_copy(update={"workers": online.workers})
    plan = online_plan(
        run, settings, budget_s=online.budget_s, checkpoint_every=online.checkpoint_every,
        recorder_seconds=online.recorder_seconds or settings.sim_seconds,
        status_every_s=online.status_every_s,
    )  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    bind_source(
        out,
        {
            "run": str(run),
            "offline_checkpoint_sha256": sha256_of(offline_checkpoint(run)),
            "sim_db_sha256": sha256_of(run / "db" / "sim.mcap"),
        },
    )
    runner = StageRunner(out, echo)
    with sigterm_as_interrupt():
        runner.run("start", out / "start.json", lambda: _start_stage(run, out))
        runner.run("training", out / "training.json", lambda: _training_stage(plan, out, echo))
        runner.run(
            "evaluation", out / "evaluation.json", lambda: _evaluation_stage(settings, out, echo)
        )
    document = _document(run, out, settings)
    write_json(out / "online.json", document)
    plots.online_figure(document, read_json(out / "training.json")["rows"], out / "online.png")
    return document


# ---------------------------------------------------------------------------------------------
# start: the offline policy as the learner's newest checkpoint


def _start_stage(run: Path, out: Path) -> None:
    from seasnake.common.checkpoints import checkpoint_name, load_checkpoint

    source = offline_checkpoint(run)
    payload = load_checkpoint(source)  # a readable learner checkpoint, or a clear error
    version = int(payload["version"])
    target = out / "training" / "checkpoints" / checkpoint_name(version)
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, target)
    write_json(
        out / "start.json",
        {
            "offline_checkpoint": str(source),
            "checkpoint": str(target),
            "version": version,
            "updates": int(payload["counters"].get("applied", 0)),
            "sha256": sha256_of(target),
            "same_file": sha256_of(target) == sha256_of(source),
        },
    )


# ---------------------------------------------------------------------------------------------
# training: the online session, observed


class _Observer:
    """Adds replay's counts to every status row, and checks the session's start once."""

    def __init__(self, out: Path, start: dict[str, Any]) -> None:
        self.out = out
        self.start = start
        self.checked = (out / "training" / "start-check.json").is_file()  # a resumed session

    def __call__(self, session: Any, status: dict[str, Any]) -> dict[str, Any]:
        from seasnake.common.bus import query_json
        from seasnake.common.keys import Keys

        keys = Keys(str(status.get("namespace")))
        replay = query_json(session, keys.replay_status, timeout=2.0) or {}
        row = {
            "replay_trials": replay.get("trials"),
            "replay_steps": replay.get("steps"),
            "replay_transitions_stored": replay.get("transitions_stored"),
            "replay_ingest_pending": replay.get("ingest_pending"),
        }
        if not self.checked:
            self.checked = True
            check = self._check_start(session, keys, status)
            write_json(self.out / "training" / "start-check.json", check)
            row["start_check"] = check
        return row

    def _check_start(self, session: Any, keys: Any, status: dict[str, Any]) -> dict[str, Any]:
        """The learner's first status (and weights, if still unchanged) against the
        offline checkpoint."""
        version, updates = int(status.get("version") or 0), int(status.get("updates") or 0)
        offline_version, offline_updates = self.start["version"], self.start["updates"]
        online_updates = updates - offline_updates
        weights = _weights_against(session, keys, Path(self.start["checkpoint"]), offline_version)
        resumed = status.get("resumed_from")
        check = {
            "resumed_from": resumed,
            "resumed_from_offline": resumed is not None
            and Path(resumed).resolve() == Path(self.start["checkpoint"]).resolve(),
            "first_version": version,
            "first_updates": updates,
            "online_updates_at_first_look": online_updates,
            "version_is_offline_plus_online_updates": version - online_updates == offline_version,
            "weights": weights,
        }
        check["started_from_offline"] = bool(
            check["resumed_from_offline"]
            and check["version_is_offline_plus_online_updates"]
            and weights.get("equal") is not False
        )
        return check


def _weights_against(session: Any, keys: Any, checkpoint: Path, version: int) -> dict[str, Any]:
    """The learner's served weights compared with ``checkpoint``'s, when still at its
    ``version`` (``equal`` is ``None`` when an online update came first)."""
    import zenoh

    from seasnake.common.checkpoints import load_checkpoint, model_from_checkpoint
    from seasnake.common.codec import FrameError, decode, require
    from seasnake.common.messages.learner import WeightsMessage

    try:
        replies = list(session.get(keys.learner_weights, timeout=5.0))
    except zenoh.ZError as exc:  # a failed look is recorded, not fatal
        return {"equal": None, "note": f"weights get failed: {exc}"}
    for reply in replies:
        if reply.ok is None:
            continue
        try:
            message, arrays = decode(reply.ok.payload.to_bytes(), WeightsMessage)
            params = require(arrays, "params", dtype="<f4", shape=(None,))
        except FrameError as exc:
            return {"equal": None, "note": f"weights frame refused: {exc}"}
        if message.version != version:
            return {
                "equal": None,
                "version": message.version,
                "note": "an online update came before the first look",
            }
        expected = model_from_checkpoint(load_checkpoint(checkpoint)).flat_params()
        return {
            "equal": bool(np.array_equal(params, expected.astype(np.float32))),
            "version": message.version,
            "params": int(params.size),
        }
    return {"equal": None, "note": "no weights reply"}


def _ingested_trials(plan: TrainingPlan) -> int:
    """Trials in the databases replay ingests (what it holds before the recorder adds any)."""
    from seasnake.common.trial_db import trial_infos

    return sum(len(trial_infos(p)) for p in plan.ingest)


def _status_rows(out: Path) -> list[dict[str, Any]]:
    path = out / "training" / "status.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _recorder_continued(plan: TrainingPlan, recorded: int) -> TrainingPlan:
    """``plan`` with the recorder's first arena after the ``recorded`` trials a previous
    session stored (a resumed recorder would otherwise record the same arenas again). A trial
    uploaded after that session's last status row is recorded once more, and replay refuses it
    as a duplicate (same content digest): stored once."""
    services = [
        w.model_copy(update={"options": {**w.options, "--seed": [str(RECORDER_SEED + recorded)]}})
        if w.name == "recorder"
        else w
        for w in plan.services
    ]
    return plan.model_copy(update={"services": services})


def _training_stage(plan: TrainingPlan, out: Path, echo: Callable[[str], None]) -> None:
    start = read_json(out / "start.json")
    ingested = _ingested_trials(plan)
    seen = [r["replay_trials"] for r in _status_rows(out) if r.get("replay_trials") is not None]
    if seen and max(seen) > ingested:
        plan = _recorder_continued(plan, max(seen) - ingested)

    def shown(row: dict[str, Any]) -> bool:
        """What the session is for has happened: every window's gradient applied, and the
        recorder's first trial in replay (then the budget may end it)."""
        applied = row.get("applied") or {}
        windows_learned = len(applied) == WINDOWS and all(n > 0 for n in applied.values())
        return windows_learned and (row.get("replay_trials") or 0) > ingested

    summary = run_training(
        plan, out / "training", echo=echo, observe=_Observer(out, start), until=shown
    )
    write_json(out / "training.json", {**summary, "rows": _status_rows(out)})


# ---------------------------------------------------------------------------------------------
# evaluation on set A


def _version(path: Path) -> int:
    return int(path.stem.rsplit("-", 1)[-1])


def _midway(checkpoints: list[Path], first: int, last: int) -> Path | None:
    """The online checkpoint nearest half-way between the offline and the final version."""
    inside = [p for p in checkpoints if first < _version(p) < last]
    if not inside:
        return None
    half = (first + last) / 2
    return min(inside, key=lambda p: abs(_version(p) - half))


def _evaluation_stage(settings: PaperSettings, out: Path, echo: Callable[[str], None]) -> None:
    from seasnake.common.comparison import summary
    from seasnake.common.evaluation import evaluate_many
    from seasnake.common.progress import Progress, format_number

    start = read_json(out / "start.json")
    training = read_json(out / "training.json")
    final = Path(training["final_checkpoint"])
    checkpoints = [Path(p) for p in training["checkpoints"] if Path(p).is_file()]
    midway = _midway(checkpoints, start["version"], _version(final))
    chosen = [final] + ([midway] if midway is not None else [])
    echo(f"  set A: {len(chosen)} online checkpoint(s) x {settings.eval_trials} arrays")
    t0 = time.monotonic()
    trials = settings.eval_trials
    with Progress("  set A", len(chosen) * trials, "run", echo=echo) as bar:
        results = evaluate_many(
            chosen, trials=trials, seed=settings.eval_seed,
            seconds=settings.eval_seconds, workers=settings.workers,
            on_trial=lambda job, score: bar.advance(
                f"v{_version(chosen[job // trials])} {format_number(score, 'cycles/m')}"
            ),
        )  # fmt: skip
    seconds = time.monotonic() - t0
    scored = [
        {"checkpoint": str(p), "version": _version(p), **summary(r.trials), "progress": r.progress}
        for p, r in zip(chosen, results, strict=True)
    ]
    write_json(
        out / "evaluation.json",
        {
            "seed": settings.eval_seed,
            "seconds": settings.eval_seconds,
            "arena_seeds": results[0].arena_seeds,
            "final": scored[0],
            "midway": scored[1] if len(scored) > 1 else None,
            "eval_s": seconds,
        },
    )


# ---------------------------------------------------------------------------------------------
# the document and the figure


def _against(online: dict[str, Any], other: dict[str, Any]) -> dict[str, Any]:
    """Fewer cycles/m is better: the relative gain and how many arrays are better."""
    better = sum(
        1
        for a, b in zip(online["trials"], other["trials"], strict=True)
        if a is not None and b is not None and a < b
    )
    gain = (
        1.0 - online["mean"] / other["mean"]
        if online["mean"] is not None and other["mean"]
        else None
    )
    return {
        "gain": gain,
        "improved": gain is not None and gain > 0,
        "better_trials": better,
        "smaller_variance": (
            online["variance"] is not None
            and other["variance"] is not None
            and online["variance"] < other["variance"]
        ),
    }


def _document(run: Path, out: Path, settings: PaperSettings) -> dict[str, Any]:
    from seasnake.common.comparison import verdict

    start = read_json(out / "start.json")
    training = read_json(out / "training.json")
    evaluation = read_json(out / "evaluation.json")
    stages = read_json(out / "stages.json")
    offline_set_a = read_json(run / "evaluation.json")["sets"]["set_a"]
    compliant = read_json(run / "calibration.json")["sets"]["set_a"]["compliant"]
    if offline_set_a["arena_seeds"] != evaluation["arena_seeds"]:
        raise RuntimeError("the online scores are not on the offline policy's arrays")
    offline = {k: offline_set_a["learned"][k] for k in ("trials", "mean", "variance", "median")}
    rows = training["rows"]
    check = next((r["start_check"] for r in rows if "start_check" in r), None)
    plan = TrainingPlan.model_validate(training["plan"])  # what the session ran
    ingested = _ingested_trials(plan)
    trials_seen = [r["replay_trials"] for r in rows if r.get("replay_trials") is not None]
    final = evaluation["final"]
    midway = evaluation["midway"]
    scores = {"online": {k: final[k] for k in ("trials", "mean", "variance", "median")}}
    return {
        "run": str(run),
        "set_a": {
            "seed": settings.eval_seed,
            "trials": settings.eval_trials,
            "seconds": settings.eval_seconds,
            "arena_seeds": evaluation["arena_seeds"],
        },
        "session": {
            "services": ["learner", "replay", *(w.name for w in plan.workers())],
            "ingest": [str(p) for p in plan.ingest],
            "recorder_seed": RECORDER_SEED,
            "budget_s": plan.budget_s,
            "checkpoint_every": plan.checkpoint_every,
        },
        "start": {**start, "check": check},
        "started_from_offline": bool(check and check["started_from_offline"]),
        "training": {
            "stop_reason": training["stop_reason"],
            "train_s": training["train_s"],
            "session_s": stages["training"]["seconds"],
            "updates": training["updates"],
            "online_updates": final["version"] - start["version"],  # one version per update
            "version": training["version"],
            "final_checkpoint": training["final_checkpoint"],
            "episodes_by_worker": training["episodes_by_worker"],
            "applied_by_worker": training["applied_by_worker"],
            "gradients": training["gradients"],
            "env_steps": rows[-1].get("env_steps") if rows else None,
            "mean_episode_return": rows[-1].get("mean_episode_return") if rows else None,
        },
        "database": {
            "ingested_trials": ingested,
            "replay_trials_first": trials_seen[0] if trials_seen else None,
            "replay_trials_last": trials_seen[-1] if trials_seen else None,
            "trials_added": (trials_seen[-1] - ingested) if trials_seen else None,
            "recorder_seconds": _option(plan, "recorder", "--seconds"),
        },
        "offline": {"checkpoint": start["offline_checkpoint"], **offline},
        "compliant": compliant,
        "online": {
            "checkpoint": final["checkpoint"],
            "version": final["version"],
            **scores["online"],
        },
        "midway": None
        if midway is None
        else {k: midway[k] for k in ("checkpoint", "version", "trials", "mean", "variance")},
        "verdict": {
            "vs_offline": _against(scores["online"], offline),
            "vs_compliant": verdict(scores["online"]["trials"], compliant["trials"])
            if scores["online"]["mean"] is not None and compliant["mean"]
            else None,  # no finite score on any array: nothing to compare
        },
        "eval_s": evaluation["eval_s"],
        "stages": stages,
    }


def _option(plan: TrainingPlan, name: str, option: str) -> float | None:
    for worker in plan.workers():
        if worker.name == name and option in worker.options:
            return float(worker.options[option][0])
    return None
