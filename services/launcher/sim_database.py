"""A small simulated trial database for a preset, generated once and cached.

The 16 robot logs alone do not teach the simulated snake (their motion-capture positions jump by
up to 20 cm between steps, so their per-step rewards are mostly noise, and they are 16 trials of
one robot's gains). A preset may therefore ask for ``sim_database``: compliant trials in
randomized peg arrays with randomized gains (``common/sim_trials.py``, the paper's database in
small), which replay ingests beside the shipped hardware database.

The file is cached under ``$SEASNAKE_CACHE_DIR`` (default ``$XDG_CACHE_HOME/seasnake`` or
``~/.cache/seasnake``), named by a hash of everything the trials depend on: the spec, the
simulator's and controller's default settings and the package version. A later session with
the same spec ingests the same file without simulating again; a changed simulator makes a new
one. Generation writes to a temporary name and renames at the end, so an interrupted run leaves
no half database under the final name.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path

from pydantic import BaseModel, Field


class SimDatabaseSpec(BaseModel):
    """How many simulated compliant trials, how long, from which generation seed."""

    trials: int = Field(default=40, ge=1, le=10_000)
    seconds: float = Field(default=15.0, gt=0, le=600)
    seed: int = Field(default=1, description="generation seed (sim_trials.trial_seed stream)")
    workers: int = Field(default=2, ge=1, le=64, description="simulation processes")


def cache_dir() -> Path:
    """Where generated databases are kept between sessions."""
    explicit = os.environ.get("SEASNAKE_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "seasnake"


def _fingerprint(spec: SimDatabaseSpec) -> str:
    """A hash of the spec and of every default the simulated trials depend on."""
    from importlib.metadata import PackageNotFoundError, version

    from seasnake.common.shape_params import ShapeParams
    from seasnake.common.sim.peg_array import PegArraySpec
    from seasnake.common.sim.world import WorldSpec

    try:
        package = version("seasnake")
    except PackageNotFoundError:
        package = "source"
    content = {
        "spec": spec.model_dump(exclude={"workers"}),  # workers do not change the trials
        "world": WorldSpec().model_dump(mode="json"),
        "pegs": PegArraySpec().model_dump(mode="json"),
        "params": ShapeParams().model_dump(mode="json"),
        "package": package,
    }
    digest = hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()
    return digest[:16]


def database_path(spec: SimDatabaseSpec) -> Path:
    """The cached database's path (it may not exist yet)."""
    return cache_dir() / f"sim-trials-{spec.trials}x{spec.seconds:g}s-{_fingerprint(spec)}.mcap"


def ensure_database(spec: SimDatabaseSpec, echo: Callable[[str], None] = print) -> Path:
    """The cached database of ``spec``, generated first when it is not there."""
    from seasnake.common.progress import Progress
    from seasnake.common.sim_trials import generate_trials

    path = database_path(spec)
    if path.is_file():
        echo(f"simulated trials: {path} (cached)")
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    echo(
        f"simulated trials: generating {spec.trials} compliant trials of {spec.seconds:g} s "
        f"with {spec.workers} processes (once; cached in {path.parent})"
    )

    with Progress("  simulated trials", spec.trials, "trial", echo=echo) as bar:
        written = generate_trials(
            spec.trials, spec.seconds, spec.workers, spec.seed, partial,
            on_trial=lambda _index, _trial: bar.advance(),
        )  # fmt: skip
    if written != spec.trials:
        raise RuntimeError(f"generated {written} of {spec.trials} simulated trials")
    partial.replace(path)
    return path
