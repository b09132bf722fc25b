"""Every knob of the paper experiment in one model, with the paper's values as defaults.

Sartoretti et al. (ICRA 2018): 310 compliant trials of about 15 s in randomized peg arrays, the
diagonal terms of M, B, K from U[0.5, 5]; 6 offline workers, one per window, 50,000 episodes of
89 steps each; Adam 1e-4; 15 evaluation trials per controller (here 30 per set, with a paired
test: ``common/comparison.py``; the validation curve has 10 arrays of its own). ``quick()`` is
the same pipeline cut to fit a fresh 2-core machine in well under 15 minutes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

#: What ``--quick`` changes: 10 simulated trials, 120 s of training, 6 arrays per evaluation
#: set, 4 validation points on 2 arrays.
QUICK: dict[str, object] = {
    "sim_trials": 10,
    "budget_s": 120.0,
    "checkpoint_every": 2_000,
    "max_validation_points": 4,
    "validation_trials": 2,
    "validation_seconds": 10.0,
    "eval_trials": 6,
}


class PaperSettings(BaseModel):
    out: Path
    quick: bool = False
    workers: int = Field(default=2, ge=1, description="processes for the simulation stages")
    # (a) the simulated database
    sim_trials: int = Field(default=310, ge=1, description="simulated trials")
    sim_seconds: float = Field(default=15.0, gt=0)
    sim_seed: int = Field(default=1, description="generation seed (trial_seed stream)")
    sim_max_s: float | None = Field(
        default=None,
        gt=0,
        description="time box of the database stage in seconds, keeping what finished",
    )
    # (b) training through the service
    budget_s: float = Field(default=1800.0, gt=0, description="training wall-clock at most")
    episodes_per_worker: int = Field(default=50_000, ge=1)
    windows: list[int] = Field(default_factory=lambda: list(range(6)))
    train_source: Literal["hardware", "sim"] | None = Field(
        default="sim",
        description="trials the workers learn from (None: both); both are ingested. Default "
        "sim: the robot's motion-capture positions jump by up to 20 cm between steps, so its "
        "per-step rewards are mostly noise (docs/results.md, 'The training signal')",
    )
    lr: float = Field(default=1e-4, gt=0)
    checkpoint_every: int = Field(default=5_000, ge=1, description="updates between points")
    max_validation_points: int = Field(default=6, ge=1)
    validation_trials: int = Field(default=10, ge=1)
    validation_seconds: float = Field(default=15.0, gt=0)
    validation_seed: int = Field(default=7, description="evaluation_seeds stream, fixed")
    # (c) evaluation: set A (the project's standing seed 0) and held-out set B
    eval_trials: int = Field(default=30, ge=1, description="arrays per evaluation set")
    eval_seconds: float = Field(default=15.0, gt=0)
    eval_seed: int = 0
    heldout_seed: int = Field(default=20261215, description="never used to choose anything")
    open_loop_sets: list[str] = Field(
        default_factory=lambda: ["validation", "set_a", "set_b"],
        description="array sets the open-loop gait is run on (calibration, before training)",
    )
    # data
    hardware_db: Path | None = Field(default=None, description="default: the shipped database")

    @classmethod
    def quick_settings(cls, out: Path, **overrides: object) -> PaperSettings:
        """The pipeline cut to minutes (:data:`QUICK`)."""
        values: dict[str, object] = {"out": out, "quick": True, **QUICK}
        values.update(overrides)
        return cls.model_validate(values)


class OnlineSettings(BaseModel):
    """``seasnake experiment online`` (``online.run_online``): which finished paper run to
    start from, and the online session's budget."""

    model_config = ConfigDict(extra="forbid")

    run: Path = Field(description="a finished `seasnake experiment paper` output folder")
    out: Path = Field(description="output folder (resumable)")
    budget_s: float = Field(default=1800.0, ge=1.0, description="online training wall-clock (s)")
    workers: int | None = Field(
        default=None, ge=1, description="evaluation processes (default: the run's)"
    )
    checkpoint_every: int = Field(
        default=500, ge=1, description="learner updates between checkpoints"
    )
    recorder_seconds: float | None = Field(
        default=None, ge=0.1, description="length of each recorded trial (default: the run's)"
    )
    status_every_s: float = Field(default=10.0, gt=0, description="seconds between status rows")
    algorithm: Literal["a3c", "ppo"] = Field(
        default="a3c",
        description="a3c: the robot's shape (body + 6 window workers, recorder) for --budget "
        "seconds; ppo: services/learner/ppo_windows.py in one process for --iterations",
    )
    start: Literal["offline", "scratch"] = Field(
        default="offline", description="PPO's start: the run's offline policy, or fresh weights"
    )
    iterations: int = Field(default=80, ge=1, description="PPO iterations (--algorithm ppo)")
    seed: int = Field(default=0, description="PPO's seed (--algorithm ppo)")
