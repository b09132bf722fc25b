"""The simulated trial database: the compliant controller run in randomized peg arrays.

This is the paper's 310-trial database made in simulation: each trial is one seeded arena and,
with ``randomize_gains``, the diagonal terms of M, B and K drawn uniformly from [0.5, 5] (the
paper's 6 numbers: an amplitude and a frequency term per matrix, see :func:`randomized_params`).
Trials are :class:`~seasnake.common.trial_db.Trial` records with ``source="sim"``, so everything
that reads hardware imports (``seasnake trials info/score/episode``, the replay server) reads
them unchanged.

Determinism: a trial depends only on its seed (the arena, the gains and the physics are all
derived from it, and each trial rebuilds its simulation from scratch), so
:func:`generate_trials` gives the same trials for the same seed whatever the number of workers.
Trial ``i`` of a run with seed ``S`` uses trial seed ``trial_seed(S, i)``.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

from seasnake.common.interrupts import interrupts_deferred
from seasnake.common.process_pool import pool_imap
from seasnake.common.shape_control import ShapeController
from seasnake.common.shape_params import ShapeParams
from seasnake.common.sim.peg_array import PegArraySpec, sample_arena
from seasnake.common.sim.robot import SimulatedSnake, start_angles
from seasnake.common.sim.world import SnakeWorld, WorldSpec
from seasnake.common.trial_db import Trial, TrialWriter, write_trials

#: The paper's range for the randomized admittance diagonals.
GAIN_RANGE = (0.5, 5.0)


def trial_seed(run_seed: int, index: int) -> int:
    """Seed of trial ``index`` in a generation run seeded ``run_seed`` (stable, spread out)."""
    sequence = np.random.SeedSequence([int(run_seed), int(index)])
    return int(sequence.generate_state(1, dtype=np.uint32)[0] & 0x7FFFFFFF)


def randomized_params(
    seed: int, base: ShapeParams | None = None, *, per_window: bool = False
) -> ShapeParams:
    """``base`` with the diagonals of M, B and K drawn from U[0.5, 5] (seeded).

    The paper's randomization (default): per trial, 6 numbers, the amplitude and the frequency
    term of each matrix, shared by all windows (the robot's windows are identical controllers,
    and the one learned policy, which does not see the gains, serves all of them).
    ``per_window``: every one of the 2W diagonal elements of each matrix drawn on its own (the
    former behaviour, 36 numbers per trial).
    """
    base = base if base is not None else ShapeParams()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x6A1]))
    low, high = GAIN_RANGE
    windows = base.n_windows
    if per_window:
        draws = rng.uniform(low, high, size=(3, base.shape_size))
    else:
        pairs = rng.uniform(low, high, size=(3, 2))  # (M, B, K) x (amplitude, frequency)
        draws = np.repeat(pairs, windows, axis=1)
    return base.with_diagonals(
        M=tuple(draws[0].tolist()), B=tuple(draws[1].tolist()), K=tuple(draws[2].tolist())
    )


class TrialCancelled(Exception):
    """A trial stopped before its end by its caller's ``cancelled`` (nothing of it is kept)."""


def run_compliant_trial(
    seed: int,
    seconds: float = 15.0,
    params: ShapeParams | None = None,
    randomize_gains: bool = True,
    *,
    world: WorldSpec | None = None,
    pegs: PegArraySpec | None = None,
    name: str | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> Trial:
    """Run the compliant controller for ``seconds`` in the arena of ``seed``; return the trial.

    ``params`` are the controller's constants (defaults: the robot's); with ``randomize_gains``
    the diagonal terms of M, B and K are replaced by seeded draws from [0.5, 5]
    (:func:`randomized_params`). ``cancelled``, checked every control step, raises
    :class:`TrialCancelled` when it returns true (a recorder asked to stop does not finish a
    trial no one will store).
    """
    if not seconds > 0:
        raise ValueError(f"seconds must be positive, got {seconds}")
    base = params if params is not None else ShapeParams()
    trial_params = randomized_params(seed, base) if randomize_gains else base
    world_spec = world if world is not None else WorldSpec()
    peg_spec = pegs if pegs is not None else PegArraySpec()
    steps = max(1, round(seconds / trial_params.dt))
    controller = ShapeController(trial_params, mode="compliant")
    arena = sample_arena(seed, peg_spec, world_spec.body, start_angles(trial_params))
    with SnakeWorld(world_spec) as sim_world:
        snake = SimulatedSnake(sim_world, controller)
        snake.reset(arena)
        initial_shape = controller.x
        records = []
        for _ in range(steps):
            if cancelled is not None and cancelled():
                raise TrialCancelled(f"trial of seed {seed} cancelled after {len(records)} steps")
            records.append(snake.record_step())
    return Trial(
        name=name if name is not None else f"sim-{seed}",
        source="sim",
        controller="compliant",
        params=trial_params,
        tau_ext=np.array([r.tau_ext for r in records]),
        shape_force=np.array([r.shape_force for r in records]),
        angles=np.array([r.angles for r in records]),
        phase=np.array([r.phase for r in records]),
        position=np.array([r.position for r in records]),
        desired_shape=np.array([r.desired_shape for r in records]),
        initial_shape=initial_shape,
        window_states=np.array([r.window_states for r in records]),
        verified=False,
        seed=int(seed),
        extra={
            "simulator": "pybullet",
            "seconds": float(seconds),
            "randomized_gains": bool(randomize_gains),
            "peg_density": peg_spec.peg_density,
            "pegs": len(arena.pegs),
            "heading": arena.heading,
        },
    )


def _generate_one(job: tuple[int, int, float]) -> tuple[int, Trial]:
    """Worker-process entry: trial ``index`` of the run (module-level for spawn)."""
    run_seed, index, seconds = job
    seed = trial_seed(run_seed, index)
    return index, run_compliant_trial(seed, seconds, name=f"sim-{run_seed}-{index:04d}")


def parts_dir(out: Path | str) -> Path:
    """Where a generation run keeps each finished trial as its own small database until the
    run completes (``DB.mcap`` -> ``DB.mcap.parts/``): what a killed run leaves behind."""
    out = Path(out)
    return out.with_name(out.name + ".parts")


def generate_trials(
    n: int,
    seconds: float,
    workers: int,
    seed: int,
    out: Path | str,
    on_trial: Callable[[int, Trial], None] | None = None,
    indices: list[int] | None = None,
) -> int:
    """Generate ``n`` compliant trials into the database ``out`` with ``workers`` processes.

    Each finished trial is written as it arrives (in arrival order; trial names carry their
    index): to ``out``'s writer, and to its own one-trial database in :func:`parts_dir`. After an
    interruption that Python sees (Ctrl-C, SIGTERM, an error) ``out`` is closed properly with
    every finished trial (and the parts folder is removed); after a kill (SIGKILL, power loss)
    the parts folder holds them, each a readable database. ``on_trial`` is called with
    (index, trial) after each write (e.g. a progress bar; an exception it raises ends the run
    the same way, keeping what finished). ``indices``: only these trials of the run (to finish
    an interrupted one). Returns the number of trials written.
    """
    if n < 0:
        raise ValueError(f"the number of trials must be >= 0, got {n}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    out = Path(out)
    parts = parts_dir(out)
    parts.mkdir(parents=True, exist_ok=True)
    wanted = range(n) if indices is None else [i for i in indices if 0 <= i < n]
    jobs = [(int(seed), i, float(seconds)) for i in wanted]
    writer = TrialWriter(out)

    def keep(index: int, trial: Trial) -> None:
        with interrupts_deferred():
            # Written aside and renamed: a kill mid-write never leaves a torn NNNNN.mcap.
            part = parts / f"{index:05d}.mcap"
            aside = part.with_name(f".{part.name}.tmp")
            write_trials(aside, [trial])
            os.replace(aside, part)
            writer.add(trial)
        if on_trial is not None:
            on_trial(index, trial)

    try:
        for index, trial in pool_imap(_generate_one, jobs, workers, ordered=False):
            keep(index, trial)
    finally:
        # Keep what finished, also when interrupted: close (not abort) the writer; once the
        # database is complete, the parts are redundant.
        writer.close()
        shutil.rmtree(parts, ignore_errors=True)
    return writer.count
