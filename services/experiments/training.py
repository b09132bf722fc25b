"""A training run of the real service, driven from outside: ``seasnake up`` on a compose file
derived from the installed one.

The experiment does not reach into the learner, replay or actors: it writes a compose file with
the services it needs (the learner with its checkpoint and TensorBoard folders, the replay server
ingesting the trial databases, and the plan's worker services: one ``offline`` worker per window
as in the paper, or any other worker services of the installed compose file, e.g. ``body`` +
``window-N`` + ``recorder`` for online learning), starts ``seasnake up`` on it as a subprocess,
follows the learner's public status over the bus, and ends the session with SIGINT (a clean
stop: actors, then the learner's final checkpoint, then replay) when every learning worker has
its episodes or the budget is spent. Whatever the launcher does for any session (security,
restart policies, process groups) it does here too.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, Field

from seasnake.common.bus import free_endpoint
from seasnake.common.progress import format_number, format_seconds
from seasnake.services.experiments.stages import write_json


class WorkerService(BaseModel):
    """One worker service of the installed compose file, run in the session under ``name``."""

    source: str = Field(description="its service in the compose file: offline, body, window-0 ...")
    name: str = Field(description="its name in the session (with credentials, its actor id)")
    options: dict[str, list[str]] = Field(
        default_factory=dict, description="command options set (replacing the compose file's)"
    )
    learns: bool = Field(
        default=True,
        description="pushes gradients: the session's start, episodes and stop follow these",
    )


class TrainingPlan(BaseModel):
    """What one training session runs and when it ends."""

    ingest: list[Path] = Field(description="trial databases the replay server ingests")
    windows: list[int] = Field(
        default_factory=lambda: list(range(6)), description="one offline worker each"
    )
    services: list[WorkerService] = Field(
        default_factory=list, description="further worker services (e.g. body, window-N)"
    )
    episodes_per_worker: int = Field(default=50_000, ge=1, description="the paper's 50,000")
    budget_s: float = Field(default=1800.0, gt=0, description="training wall-clock at most")
    lr: float = Field(default=1e-4, gt=0, description="Adam, the paper's 1e-4")
    checkpoint_every: int = Field(default=10_000, ge=1, description="updates between checkpoints")
    seed: int = 0
    status_every_s: float = Field(default=10.0, gt=0)
    extra_env: dict[str, str] = Field(
        default_factory=dict, description="set on every worker (e.g. a loss option)"
    )

    def workers(self) -> list[WorkerService]:
        """Every worker service of the session: the offline ones, then ``services``."""
        offline = [
            WorkerService(
                source="offline",
                name=f"offline-{window}",
                options={"--window": [str(window)], "--seed": [str(self.seed * 100 + window)]},
            )
            for window in self.windows
        ]
        return [*offline, *self.services]

    def learners(self) -> list[str]:
        """Names of the workers that push gradients."""
        return [w.name for w in self.workers() if w.learns]


#: how far past the budget a session waits for ``run_training``'s ``until`` condition
UNTIL_GRACE_S = 600.0


def _absolute_binds(service: dict[str, Any], base: Path) -> None:
    """Bind mounts relative to the installed compose file, made absolute for the copy."""
    volumes = []
    for volume in service.get("volumes") or []:
        if isinstance(volume, str) and volume.startswith("."):
            source, _, rest = volume.partition(":")
            volume = f"{(base / source).resolve()}:{rest}"
        volumes.append(volume)
    if volumes:
        service["volumes"] = volumes


def _with_options(command: list[str], options: dict[str, list[str]]) -> list[str]:
    """``command`` without any of ``options``' names, then each option with its values."""
    kept: list[str] = []
    skipping = False
    for token in command:
        if token.startswith("--"):
            skipping = token.split("=", 1)[0] in options
        if not skipping:
            kept.append(token)
    for name, values in options.items():
        for value in values:
            kept += [name, value]
    return kept


def write_compose(plan: TrainingPlan, run_dir: Path, source: Path) -> Path:
    """The session's compose file (``run_dir/compose.yaml``), derived from ``source``."""
    document = yaml.safe_load(source.read_text())
    services = document["services"]
    base = source.resolve().parent
    router = next(
        name for name, s in services.items() if (s.get("labels") or {}).get("org.seasnake.local")
    )
    learner, replay = (dict(services[n]) for n in ("learner", "replay"))
    for service in (learner, replay):
        _absolute_binds(service, base)
    learner["command"] = _with_options(
        list(learner["command"]),
        {
            "--checkpoint-dir": [str(run_dir / "checkpoints")],
            "--tensorboard-dir": [str(run_dir / "tensorboard")],
            "--checkpoint-every-updates": [str(plan.checkpoint_every)],
            "--checkpoint-every-s": ["0"],
            "--keep-checkpoints": ["100000"],
            "--lr": [str(plan.lr)],
            "--seed": [str(plan.seed)],
        },
    )
    learner.pop("volumes", None)
    replay["command"] = _with_options(
        list(replay["command"]),
        {"--data-dir": [str(run_dir / "replay")], "--ingest": [str(p) for p in plan.ingest]},
    )
    replay.pop("volumes", None)
    chosen: dict[str, Any] = {router: services[router], "learner": learner, "replay": replay}
    for spec in plan.workers():
        if spec.source not in services:
            raise ValueError(f"{source}: no service {spec.source!r} to run as {spec.name!r}")
        worker = dict(services[spec.source])
        _absolute_binds(worker, base)
        worker.pop("deploy", None)  # one process each: the plan names every one
        worker.pop("profiles", None)
        worker["restart"] = "on-failure"
        worker["command"] = _with_options(list(worker["command"]), spec.options)
        worker["environment"] = {
            **(worker.get("environment") or {}),
            **plan.extra_env,
        }  # the actor id is the service's (with credentials, the certificate's name)
        chosen[spec.name] = worker
    document["services"] = chosen
    document.pop("volumes", None)
    path = run_dir / "compose.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def _by_worker(status: dict[str, Any], names: list[str], field: str) -> dict[str, int]:
    """``field`` of each of the learning workers ``names`` in the learner's status."""
    actors = status.get("actors") if isinstance(status.get("actors"), list) else []
    return {
        str(a.get("id")): int(a.get(field) or 0)
        for a in actors
        if isinstance(a, dict) and str(a.get("id", "")) in names
    }


def _status_row(status: dict[str, Any], elapsed: float, names: list[str]) -> dict[str, Any]:
    gradients = status.get("gradients") or {}
    return {
        "elapsed_s": round(elapsed, 1),
        "version": status.get("version"),
        "updates": status.get("updates"),
        "updates_per_s": status.get("updates_per_s"),
        "losses": status.get("losses"),
        "grad_norm": status.get("grad_norm"),
        "clipped": gradients.get("clipped"),
        "rejected": gradients.get("rejected"),
        "episodes": status.get("episodes"),
        "env_steps": status.get("env_steps"),
        "mean_episode_return": status.get("mean_episode_return"),
        "workers": _by_worker(status, names, "episodes"),
        "applied": _by_worker(status, names, "applied"),
    }


def _connect(opener: Callable[[], Any], process: subprocess.Popen[bytes]) -> Any:
    """A session to the launcher's router, once it listens (the launcher starts it first)."""
    import zenoh

    end = time.monotonic() + 120.0
    while True:
        try:
            return opener()
        except (zenoh.ZError, OSError, ValueError):  # not listening yet, credentials not made
            if process.poll() is not None or time.monotonic() > end:
                raise
            time.sleep(0.5)


def run_training(
    plan: TrainingPlan,
    run_dir: Path,
    echo: Callable[[str], None] = print,
    compose_source: Path | None = None,
    observe: Callable[[Any, dict[str, Any]], dict[str, Any]] | None = None,
    until: Callable[[dict[str, Any]], bool] | None = None,
) -> dict[str, Any]:
    """Run the session to its end; write and return ``run_dir/summary.json``.

    Resumable: the learner resumes from the newest checkpoint in ``run_dir/checkpoints``, and
    the budget left is the plan's less the training time already spent (``progress.json``).
    ``observe(session, learner_status)``, when given, is called for every status row with the
    session's reader connection; what it returns is added to the row (e.g. replay's status).
    ``until(row)``, when given, must have held for some status row before the budget ends the
    session (e.g. "the recorder's first trial is in replay"): the budget is then extended, by
    at most ``UNTIL_GRACE_S``, so that a slow start changes how long a session takes, not what
    it shows.
    """
    from seasnake.deploy import COMPOSE_FILE

    run_dir = run_dir.resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    progress = _Progress(run_dir / "progress.json")
    left = plan.budget_s - progress.spent
    endpoint, namespace = free_endpoint(), f"paper{os.getpid()}"
    argv = _launcher_argv(plan, run_dir, compose_source or COMPOSE_FILE, left, endpoint, namespace)
    echo(
        f"training: {', '.join(w.name for w in plan.workers())}, budget {left:.0f} s, "
        f"router {endpoint}"
    )
    follow = _Follow(plan, left, progress, echo, observe, until)
    with (run_dir / "launcher.log").open("ab") as launcher_log:
        process = subprocess.Popen(
            argv, stdout=launcher_log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )
        session = None
        try:
            session = _connect(lambda: _reader_session(run_dir, endpoint, namespace), process)
            with (run_dir / "status.jsonl").open("a") as rows:
                follow.run(session, process, namespace, rows)
        finally:
            stop_launcher(process)
            if session is not None:
                session.close()
    return _write_summary(plan, run_dir, follow, process.returncode, progress)


class _Progress:
    """The training time spent so far (``progress.json``): what a resumed run's budget lacks."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.spent = float(json.loads(path.read_text())["train_s"]) if path.is_file() else 0.0

    def write(self, train_s: float) -> None:
        write_json(self.path, {"train_s": train_s})

    def train_s(self) -> float:
        return float(json.loads(self.path.read_text())["train_s"]) if self.path.is_file() else 0.0


def _launcher_argv(
    plan: TrainingPlan, run_dir: Path, source: Path, left: float, endpoint: str, namespace: str
) -> list[str]:
    """The session's compose file and preset written into ``run_dir``; the ``seasnake up``
    command line that runs them."""
    compose = write_compose(plan, run_dir, source)
    preset = run_dir / "session-preset.yaml"
    preset.write_text(
        yaml.safe_dump(
            {
                "description": "the experiment's training session",
                "duration": float(max(left, 1.0)) + 300.0,  # a backstop; we stop it ourselves
                "services": ["learner", "replay", *(w.name for w in plan.workers())],
                "evaluation": {"kind": "none"},
            }
        )
    )
    return [
        sys.executable, "-m", "seasnake.cli.app", "up", "-f", str(compose), "-p", str(preset),
        "--listen", endpoint, "--namespace", namespace, "--run-dir", str(run_dir / "session"),
    ]  # fmt: skip


def _reader_session(run_dir: Path, endpoint: str, namespace: str) -> Any:
    """The launcher is secure by default (a TLS router, throwaway credentials under its run
    folder): the experiment reads status with the session's reader identity."""
    from seasnake.common.bus import open_session, tls_endpoints
    from seasnake.common.bus_settings import BusSettings
    from seasnake.services.launcher.credentials import READER

    return open_session(
        BusSettings(
            zenoh_connect=[tls_endpoints([endpoint])[0]],
            namespace=namespace,
            credentials=run_dir / "session" / "credentials" / READER,
        )
    )


class _Follow:
    """Follows the learner's status until the session should end: every learning worker has
    its episodes, the budget is spent (and ``until`` held), or the start-up failed."""

    def __init__(
        self,
        plan: TrainingPlan,
        left: float,
        progress: _Progress,
        echo: Callable[[str], None],
        observe: Callable[[Any, dict[str, Any]], dict[str, Any]] | None,
        until: Callable[[dict[str, Any]], bool] | None,
    ) -> None:
        self.plan, self.left, self.progress, self.echo = plan, left, progress, echo
        self.observe, self.until = observe, until
        self.names = plan.learners()
        self.status: dict[str, Any] | None = None
        self.reason = "budget"
        self.met = until is None
        self.started = time.monotonic()
        self.train_started: float | None = None
        self.next_row = 0.0

    def run(
        self, session: Any, process: subprocess.Popen[bytes], namespace: str, rows: Any
    ) -> None:
        from seasnake.common.bus import query_json
        from seasnake.common.keys import Keys

        key = Keys(namespace).learner_status
        while True:
            if process.poll() is not None:
                self.reason = f"launcher exited ({process.returncode})"
                break
            self.status = query_json(session, key, timeout=2.0) or self.status
            stop = self._step(session, time.monotonic(), rows)
            if stop is not None:
                self.reason = stop or self.reason
                break
            time.sleep(1.0)
        if self.train_started is not None:
            self.progress.write(self.progress.spent + time.monotonic() - self.train_started)

    def _step(self, session: Any, now: float, rows: Any) -> str | None:
        """One look at the status: a row when one is due; why to stop ("" for the budget),
        or ``None`` to go on."""
        plan, names, spent = self.plan, self.names, self.progress.spent
        workers = _by_worker(self.status or {}, names, "episodes")
        applied = _by_worker(self.status or {}, names, "applied")
        if self.train_started is None and sum(applied.values()) > 0:
            self.train_started = now  # the first learning worker's gradient
            self.echo(f"training: workers pushing after {now - self.started:.0f} s of start-up")
        elapsed = 0.0 if self.train_started is None else now - self.train_started
        if self.status is not None and now >= self.next_row:
            self.next_row = now + plan.status_every_s
            self._row(session, elapsed + spent, workers, rows)
        if (
            names
            and len(workers) == len(names)
            and all(n >= plan.episodes_per_worker for n in workers.values())
        ):
            return "episodes"
        if self.train_started is None and now - self.started > 600:
            return "no worker trained within 600 s of start-up"
        if elapsed >= self.left and self.met:
            return ""
        if elapsed >= self.left + UNTIL_GRACE_S:
            return f"budget, extended {UNTIL_GRACE_S:.0f} s: the until condition never held"
        return None

    def _row(self, session: Any, train_s: float, workers: dict[str, int], rows: Any) -> None:
        assert self.status is not None
        row = _status_row(self.status, train_s, self.names)
        if self.observe is not None:
            row.update(self.observe(session, self.status))
        self.met = self.met or self.until is None or self.until(row)
        rows.write(json.dumps(row) + "\n")
        rows.flush()
        self.progress.write(train_s)
        losses = row["losses"] or {}
        self.echo(
            f"  [{format_seconds(train_s)}] updates "
            f"{format_number(row['updates'])} ({format_number(row['updates_per_s'], '/s')})"
            f" entropy {format_number(losses.get('entropy'))} episodes/worker min "
            f"{format_number(min(workers.values(), default=0))}"
        )


def stop_launcher(process: subprocess.Popen[bytes], timeout_s: float = 180.0) -> None:
    """End a ``seasnake up`` with SIGINT, as a Ctrl-C does: actors, then the learner's final
    checkpoint, then replay (killed if it outlives ``timeout_s``)."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _write_summary(
    plan: TrainingPlan, run_dir: Path, follow: _Follow, exit_code: int | None, progress: _Progress
) -> dict[str, Any]:
    """``run_dir/summary.json``: why the session ended, what the learner last said, and the
    checkpoints it left (none is an error)."""
    from seasnake.common.checkpoints import latest_checkpoint, list_checkpoints

    checkpoints = list_checkpoints(run_dir / "checkpoints")
    final = latest_checkpoint(run_dir / "checkpoints")
    status, names = follow.status or {}, follow.names
    summary = {
        "stop_reason": follow.reason,
        "launcher_exit_code": exit_code,
        "train_s": progress.train_s(),
        "budget_s": plan.budget_s,
        "updates": status.get("updates"),
        "version": status.get("version"),
        "episodes_by_worker": _by_worker(status, names, "episodes"),
        "applied_by_worker": _by_worker(status, names, "applied"),
        "episodes_target": plan.episodes_per_worker,
        "gradients": status.get("gradients"),
        "losses": status.get("losses"),
        "final_checkpoint": str(final) if final else None,
        "checkpoints": [str(p) for p in checkpoints],
        "plan": json.loads(plan.model_dump_json()),
    }
    if final is None:
        raise RuntimeError(
            f"training left no checkpoint (see {run_dir}/launcher.log): {follow.reason}"
        )
    write_json(run_dir / "summary.json", summary)
    return summary
