"""``seasnake trials ...``: the trial database (import, info, score, episode).

The ``--json`` outputs are stable contracts (tests and other tools parse them). Every error is
one line on stderr and exit code 2; ``import`` writes its database atomically, so a failed
import leaves no output file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, NoReturn

import typer

app = typer.Typer(
    help="Robot trial databases (MCAP): import, inspect, score, cut episodes.", no_args_is_help=True
)

EXIT_BAD_INPUT = 2


def _fail(message: str) -> NoReturn:
    typer.echo(f"error: {' '.join(message.split())}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def _print_json(document: dict[str, Any]) -> None:
    typer.echo(json.dumps(document, allow_nan=False))


@app.command("import")
def import_command(
    paths: list[Path] = typer.Argument(..., help=".snake files or folders holding them"),
    out: Path = typer.Option(..., "--out", "-o", help="the MCAP trial database to write"),
    allow_unverified: bool = typer.Option(
        False,
        "--allow-unverified",
        help="import compliant logs that do not reproduce (marked verified=false)",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar, no summary"),
) -> None:
    """Import robot logs (.snake) into one trial database, verifying compliant runs."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from seasnake.common.hardware_import import find_snake_files, import_snake_file
    from seasnake.common.legacy_log import LegacyLogError
    from seasnake.common.trial_db import TrialDBError, TrialWriter

    files = find_snake_files(paths)
    missing = [p for p in files if not p.is_file()]
    if missing:
        _fail(f"{missing[0]}: no such file")
    if not files:
        _fail(f"no .snake files under {', '.join(str(p) for p in paths)}")
    if out.exists() and out.is_dir():
        _fail(f"{out}: is a folder, expected a file path")
    by_name: dict[str, Path] = {}
    for path in files:  # a trial is named by its file's stem: two equal stems are ambiguous
        if path.stem in by_name:
            _fail(f"{path} and {by_name[path.stem]}: two logs named {path.stem!r}")
        by_name[path.stem] = path
    console = Console(stderr=True)
    show = not quiet and console.is_terminal
    summary: list[str] = []
    try:
        with (
            TrialWriter(out) as writer,
            Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                console=console,
                disable=not show,
                transient=True,
            ) as progress,
        ):
            task = progress.add_task("importing", total=len(files))
            for path in files:
                progress.update(task, description=path.name)
                trial = import_snake_file(path, allow_unverified=allow_unverified)
                writer.add(trial)
                error = trial.reproduction_error
                summary.append(
                    f"{trial.name}: {trial.controller}, {trial.steps} steps"
                    + ("" if error is None else f", reproduction error {error:.2e}")
                    + ("" if trial.verified or error is None else " (UNVERIFIED)")
                )
                progress.advance(task)
    except (LegacyLogError, TrialDBError) as error:
        _fail(str(error))
    except OSError as error:
        _fail(f"{out}: cannot write ({error.strerror or error})")
    if not quiet:
        for line in summary:
            typer.echo(line, err=True)
        typer.echo(f"wrote {len(files)} trials to {out}", err=True)


def _infos(db: Path) -> list[dict[str, Any]]:
    from seasnake.common.trial_db import TrialDBError, trial_infos

    try:
        return trial_infos(db)
    except TrialDBError as error:
        _fail(str(error))


@app.command("info")
def info_command(
    db: Path = typer.Argument(..., help="an MCAP trial database"),
    as_json: bool = typer.Option(False, "--json", help="machine-readable output"),
) -> None:
    """List the trials of a database."""
    rows = [
        {
            "name": info["name"],
            "source": info["source"],
            "controller": info["controller"],
            "steps": info["steps"],
            "reproduction_error": _finite_or_none(info.get("reproduction_error")),
            # a compliant hardware log that reproduced under the controller (import verifies it)
            "verified": info.get("verified") is True,
        }
        for info in _infos(db)
    ]
    if as_json:
        _print_json({"trials": rows})
        return
    for row in rows:
        error = row["reproduction_error"]
        shown = "-" if error is None else f"{error:.2e}"
        typer.echo(
            f"{row['name']:<24} {row['source']:<9} {row['controller']:<10} "
            f"{row['steps']:>7} steps  reproduction error {shown:<8}  "
            + ("verified" if row["verified"] else "unverified")
        )


def _trials(db: Path, names: list[str] | None = None):
    from seasnake.common.trial_db import TrialDBError, read_trials

    try:
        yield from read_trials(db, names=names)
    except TrialDBError as error:
        _fail(str(error))


def _stats(scores: list[float]) -> tuple[float, float, int]:
    import numpy as np

    values = np.array(scores, dtype=np.float64)
    finite = values[np.isfinite(values)]
    if not finite.size:
        return math.nan, math.nan, 0
    return float(finite.mean()), float(finite.var(ddof=0)), int(finite.size)


@app.command("score")
def score_command(
    db: Path = typer.Argument(..., help="an MCAP trial database"),
    controller: str | None = typer.Option(
        None, "--controller", help="only trials of this controller (compliant, learned, policy)"
    ),
    as_json: bool = typer.Option(False, "--json", help="machine-readable output"),
) -> None:
    """Gait cycles per metre of every trial (lower is better), with mean and variance per
    controller (compliant and learned trials are never averaged together)."""
    from seasnake.common.window_mdp import cycles_per_metre

    rows = []
    for trial in _trials(db):
        if controller is not None and trial.controller != controller:
            continue
        rows.append(
            {
                "name": trial.name,
                "controller": trial.controller,
                "cycles_per_m": cycles_per_metre(trial.position),
            }
        )
    groups: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(row["controller"], []).append(row)
    mean, variance, count = _stats([r["cycles_per_m"] for r in rows])
    if as_json:
        by_controller = {}
        for name, members in groups.items():
            c_mean, c_variance, c_count = _stats([r["cycles_per_m"] for r in members])
            by_controller[name] = {
                "mean": _finite_or_none(c_mean),
                "variance": _finite_or_none(c_variance),
                "trials": c_count,
            }
        _print_json(
            {
                "trials": [{**r, "cycles_per_m": _finite_or_none(r["cycles_per_m"])} for r in rows],
                "controllers": by_controller,
                # over every trial listed: one controller's when --controller is given
                "mean": _finite_or_none(mean),
                "variance": _finite_or_none(variance),
            }
        )
        return
    for name, members in groups.items():
        typer.echo(f"{name}:")
        for row in members:
            typer.echo(f"  {row['name']:<24} {row['cycles_per_m']:.4f} cycles/m")
        c_mean, c_variance, c_count = _stats([r["cycles_per_m"] for r in members])
        typer.echo(f"  {name} mean {c_mean:.4f}  variance {c_variance:.4f}  over {c_count} trials")
    if not groups:
        typer.echo(f"mean {mean:.4f}  variance {variance:.4f}  over {count} trials")


@app.command("episode")
def episode_command(
    db: Path = typer.Argument(..., help="an MCAP trial database"),
    trial_name: str = typer.Option(..., "--trial", help="trial name (the log's file stem)"),
    window: int = typer.Option(..., "--window", help="window index j (0 = head)"),
    start: int = typer.Option(..., "--start", help="first step k0 (0-based)"),
    length: int = typer.Option(89, "--length", help="episode length L"),
    reward: str = typer.Option(
        "progress", "--reward", help="progress (default), squared or distance (window_mdp)"
    ),
    labels: str = typer.Option("resync", "--labels", help="resync (default) or tracker"),
    as_json: bool = typer.Option(False, "--json", help="machine-readable output"),
) -> None:
    """One window's (state, action, reward) episode cut from a stored trial."""
    from seasnake.common.window_mdp import cut_episode

    found = next(iter(_trials(db, names=[trial_name])), None)
    if found is None:
        _fail(f"{db}: no trial named {trial_name!r}")
    try:
        episode = cut_episode(found, window, start, length, reward=reward, labels=labels)
    except ValueError as error:  # EpisodeError, or an unknown reward or label kind
        _fail(str(error))
    if as_json:
        _print_json(
            {
                "states": episode.states.tolist(),
                "actions": episode.actions.tolist(),
                "rewards": episode.rewards.tolist(),
            }
        )
        return
    for t in range(len(episode)):
        state = " ".join(f"{v: .5f}" for v in episode.states[t])
        typer.echo(f"{t:>4}  [{state}]  a={episode.actions[t]}  r={episode.rewards[t]: .3e}")
