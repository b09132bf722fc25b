"""Import of the robot's ``.snake`` logs into :class:`~seasnake.common.trial_db.Trial` records.

A compliant-controller log is *rebuilt and verified*: the controller of ``shape-control.md`` is
re-run on the logged joint torques and must reproduce the logged shape forces and commanded
angles to :data:`REPRODUCTION_TOLERANCE`; the run then also yields what the log lacks (the
per-step desired shape, phase and window states). A log that does not reproduce is not what it
claims to be and is refused, unless the caller allows it (then it is stored ``verified=False``).

A learned-policy log is imported as logged: the windows' states from ``thread_feedback``, the
actions from ``dsigmaD`` mapped to the 9 action indices, no reproduction (its controller differed
in an unknown detail). Its desired shape after step k is the (A_j, O_j) of the states at step
k+1; for the last step it is estimated as the last state plus the last increments.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from seasnake.common.legacy_log import (
    N_MODULES,
    N_WINDOWS,
    LegacyLog,
    LegacyLogError,
    read_legacy_log,
)
from seasnake.common.shape_control import A_STEP, O_STEP, ShapeController
from seasnake.common.shape_params import ShapeParams
from seasnake.common.trial_db import Trial

REPRODUCTION_TOLERANCE = 1e-9
SNAKE_SUFFIX = ".snake"


def find_snake_files(paths: Iterable[Path | str]) -> list[Path]:
    """The given files, and every ``*.snake`` under the given folders (sorted, no duplicates)."""
    found: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            found.extend(sorted(p for p in path.rglob(f"*{SNAKE_SUFFIX}") if p.is_file()))
        else:
            found.append(path)
    unique: dict[Path, None] = {}
    for path in found:
        unique.setdefault(path.resolve(), None)
    return list(unique)


def _diagonal(value: object) -> tuple[float, ...] | None:
    array = np.asarray(value, dtype=np.float64) if value is not None else None
    if array is None or array.shape != (2 * N_WINDOWS, 2 * N_WINDOWS):
        return None
    return tuple(float(v) for v in np.diag(array))


def params_from_log(log: LegacyLog) -> ShapeParams:
    """The run's constants as :class:`ShapeParams` (spec defaults where the log has none).

    The admittance gains come from ``snakeNom`` (never mutated); tauD from ``snakeCompl``'s final
    value, whose per-block first element the window shift never changes.
    """
    const = log.constants["snakeConst"]
    windows = log.constants["windows"]
    compl = log.constants["snakeCompl"]
    nom = log.constants["snakeNom"]
    data: dict[str, object] = {"n_modules": N_MODULES, "n_windows": N_WINDOWS}
    for key, struct, attr in (
        ("ws0", const, "spFreq"),
        ("wT", const, "tmFreq"),
        ("A0", const, "ampEvn"),
        ("steepness", compl, "slope"),
    ):
        value = struct.get(attr)
        if isinstance(value, int | float) and not isinstance(value, bool):
            data[key] = float(value)
    dt = log.constants.get("dt")
    if isinstance(dt, float):
        data["dt"] = dt
    for struct, attr, count in (
        (const, "numModules", N_MODULES),
        (windows, "numWindows", N_WINDOWS),
    ):
        if struct.get(attr) not in (None, count):
            raise LegacyLogError(log.path, f"{attr} is {struct.get(attr)!r}, expected {count}")
    for key, attr in (("M", "MdPrime"), ("B", "BdPrime"), ("K", "KdPrime")):
        diagonal = _diagonal(nom.get(attr))
        if diagonal is not None:
            data[key] = diagonal
    tau_d = compl.get("tau_D")
    if tau_d is not None and np.size(tau_d) == 2 * N_WINDOWS:
        blocks = np.asarray(tau_d, dtype=np.float64).reshape(2, N_WINDOWS)
        data["tauD"] = (float(blocks[0, 0]),) * N_WINDOWS + (float(blocks[1, 0]),) * N_WINDOWS
    try:
        return ShapeParams.model_validate(data)
    except ValidationError as error:
        first = error.errors()[0]
        reason = f"invalid constants ({first['loc']}: {first['msg']})"
        raise LegacyLogError(log.path, reason) from None


def reproduce_compliant(log: LegacyLog, params: ShapeParams) -> tuple[float, dict[str, np.ndarray]]:
    """Re-run the compliant controller on the logged torques.

    Returns the max absolute error against the logged forces and angles, and the rebuilt
    per-step arrays (``shape_force``, ``angles``, ``phase``, ``desired_shape``,
    ``window_states``, ``initial_shape``).
    """
    ctrl = ShapeController(params, mode="compliant")
    n, w = log.steps, params.n_windows
    force = np.empty((n, 2 * w))
    angles = np.empty((n, params.n_modules))
    phase = np.empty(n)
    desired = np.empty((n, 2 * w))
    states = np.empty((n, w, 7))
    initial = ctrl.x
    for k in range(n):
        tau = log.tau_ext[k]
        states[k] = ctrl.window_states(tau)
        angles[k] = ctrl.step(tau)
        force[k] = ctrl.force
        phase[k] = ctrl.theta
        desired[k] = ctrl.x
    error = max(
        float(np.max(np.abs(force - log.tau_applied), initial=0.0)),
        float(np.max(np.abs(angles - log.commanded_angles), initial=0.0)),
    )
    rebuilt = {
        "shape_force": force,
        "angles": angles,
        "phase": phase,
        "desired_shape": desired,
        "window_states": states,
        "initial_shape": initial,
    }
    return error, rebuilt


def increments_to_actions(dsigma: np.ndarray, path: Path | str = "<log>") -> np.ndarray:
    """(n, 2W) applied increments (amplitudes then frequencies) -> (n, W) action indices."""
    w = dsigma.shape[1] // 2
    indices = []
    for block, step in ((dsigma[:, :w], A_STEP), (dsigma[:, w:], O_STEP)):
        sign = np.rint(block / step)
        if np.any(np.abs(sign) > 1) or np.any(np.abs(block - sign * step) > 1e-9):
            raise LegacyLogError(path, f"dsigmaD holds increments other than 0 and +-{step}")
        indices.append(sign.astype(np.int64) + 1)
    return 3 * indices[0] + indices[1]


def _learned_arrays(log: LegacyLog, params: ShapeParams) -> dict[str, np.ndarray]:
    assert log.window_states is not None and log.dsigma is not None
    w = params.n_windows
    states = log.window_states
    shape = np.concatenate([states[:, :, 1], states[:, :, 2]], axis=1)  # x before each step
    desired = np.empty_like(shape)
    desired[:-1] = shape[1:]
    desired[-1] = shape[-1] + log.dsigma[-1]
    desired[-1, w:] = np.maximum(desired[-1, w:], 0.01)
    return {
        "shape_force": log.tau_applied,
        "angles": log.commanded_angles,
        "phase": np.cumsum(np.full(log.steps, params.wT * params.dt)),
        "desired_shape": desired,
        "window_states": states,
        "initial_shape": shape[0],
    }


def trial_from_log(log: LegacyLog, allow_unverified: bool = False) -> Trial:
    """Build the :class:`Trial` of a parsed log (reproducing it when it is compliant)."""
    if log.steps == 0:
        raise LegacyLogError(log.path, "the log has no control steps")
    params = params_from_log(log)
    logged_actions = None
    extra: dict[str, object] = dict(log.extra)
    direction = log.path.stem.split("-")[0]
    if direction in ("forward", "reverse"):
        extra["direction"] = direction
    if log.controller == "compliant":
        error, arrays = reproduce_compliant(log, params)
        verified = error <= REPRODUCTION_TOLERANCE
        if not verified and not allow_unverified:
            raise LegacyLogError(
                log.path,
                f"compliant log does not reproduce (max error {error:.3g} > "
                f"{REPRODUCTION_TOLERANCE:g}); pass --allow-unverified to import it unverified",
            )
        reproduction_error: float | None = error
    else:
        arrays = _learned_arrays(log, params)
        logged_actions = increments_to_actions(log.dsigma, log.path)
        reproduction_error = None
        verified = False
        extra["last_desired_shape_estimated"] = True
    return Trial(
        name=log.path.stem,
        source="hardware",
        controller="compliant" if log.controller == "compliant" else "learned",
        params=params,
        tau_ext=log.tau_ext,
        position=log.position,
        logged_actions=logged_actions,
        original_file=log.path.name,
        reproduction_error=reproduction_error,
        verified=verified,
        seed=None,
        extra=extra,
        **arrays,
    )


def import_snake_file(path: Path | str, allow_unverified: bool = False) -> Trial:
    """Read, check and convert one ``.snake`` file; raises :class:`LegacyLogError`."""
    return trial_from_log(read_legacy_log(path), allow_unverified=allow_unverified)
