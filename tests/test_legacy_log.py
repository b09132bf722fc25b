"""The restricted ``.snake`` reader: real logs parse, hostile and broken files are refused.

This module also holds the writer of *synthetic* ``.snake`` logs (same structure as the robot's,
controller run on random torques, with a ``__main__.Struct`` class), which the import and CLI
tests use as "other logs of the same format" that no test has seen before.
"""

from __future__ import annotations

import contextlib
import math
import pickle
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from seasnake.common.legacy_log import (
    LegacyLogError,
    LegacyStruct,
    load_restricted,
    read_legacy_log,
)
from seasnake.common.shape_control import ACTION_INCREMENTS, ShapeController
from seasnake.common.shape_params import ShapeParams

COMPLIANT_HEADER = (
    "tau_Ext, tau_Applied, snakeNom, snakeCompl, windows, commanded_angles, current_time, "
    "reward, oldpos, currentpos"
)
LEARNED_HEADER = (
    "tau_Ext, tau_Applied, dsigmaD, thread_feedback, snakeNom, snakeCompl, windows, "
    "commanded_angles, current_time, reward, oldpos, currentpos"
)


class Struct:
    """Stand-in for the robot code's attribute bag, pickled as ``__main__.Struct``."""

    def __init__(self, **fields: object) -> None:
        self.__dict__.update(fields)


Struct.__module__ = "__main__"
Struct.__qualname__ = "Struct"


@contextlib.contextmanager
def _struct_in_main() -> Iterator[None]:
    """Make ``Struct`` resolvable as ``__main__.Struct`` while pickling (as on the robot)."""
    main = sys.modules["__main__"]
    had = hasattr(main, "Struct")
    previous = getattr(main, "Struct", None)
    main.Struct = Struct
    try:
        yield
    finally:
        if had:
            main.Struct = previous
        else:
            del main.Struct


def synthetic_snake_records(
    n_steps: int = 300,
    seed: int = 0,
    controller: str = "compliant",
    params: ShapeParams | None = None,
    dropout: tuple[int, int] | None = (40, 60),
    tamper: float = 0.0,
) -> list[object]:
    """The records of a ``.snake`` log of the robot's format: our controller on random torques.

    Compliant logs reproduce exactly (unless ``tamper`` adds an offset to the logged forces);
    learned logs carry random increments and the policy-mode window states.
    """
    rng = np.random.default_rng(seed)
    params = params or ShapeParams().with_diagonals(K=[5.0] * 6 + [1.0] * 6)
    learned = controller == "learned"
    ctrl = ShapeController(params, mode="policy" if learned else "compliant")
    w = params.n_windows
    tau_d = np.array(params.tauD).reshape(12, 1)
    const = Struct(
        ampOdd=0,
        ampEvn=params.A0,
        numWaves=1.5,
        numModules=params.n_modules,
        spFreq=params.ws0,
        tmFreq=params.wT,
    )
    windows = Struct(numWindows=w, steerIndex=1, origin=1, array=np.zeros((1, w + 1)))
    compl = Struct(slope=int(params.steepness), tau_D=tau_d, amp=np.zeros((1, w)))
    nom = Struct(
        MdPrime=np.diag(params.M),
        BdPrime=np.diag(params.B),
        KdPrime=np.diag(params.K),
        sigma_Nom=np.zeros((19, 1)),
        scale=1,
        steer=0,
    )
    records: list[object] = [
        (
            "snakeConst, windows, snakeCompl, snakeNom, dt, GLOBAL_EP, fakedt",
            const,
            windows,
            compl,
            nom,
            params.dt,
            seed,
            0.03,
        ),
        (LEARNED_HEADER if learned else COMPLIANT_HEADER,),
    ]
    position = np.array([0.1, 0.05, -0.2])
    heading = rng.uniform(0, 2 * math.pi)
    for k in range(n_steps):
        tau = rng.normal(scale=0.6, size=params.n_modules)
        states = ctrl.window_states(tau)
        force = ctrl.shape_force(tau) + tamper
        actions = rng.integers(0, 9, size=w) if learned else None
        angles = ctrl.step(tau, actions)
        old = position.copy()
        position = position + 0.002 * np.array([math.cos(heading), 0.0, math.sin(heading)])
        position = position + rng.normal(scale=1e-4, size=3)
        missing = dropout is not None and dropout[0] <= k < dropout[1]
        row: list[object] = [[np.float64(t) for t in tau], force.reshape(12, 1)]
        if learned:
            increments = ACTION_INCREMENTS[actions]
            row.append(np.concatenate([increments[:, 0], increments[:, 1]]).reshape(1, 12))
            row.append([{"reward": np.float64(0.0), "state": states[j].copy()} for j in range(w)])
        row += [nom, compl, windows, angles.reshape(-1, 1), 0.01, np.float64(0.0)]
        row += [float("nan") if missing else old, float("nan") if missing else position.copy()]
        records.append(tuple(row))
    return records


def pickle_records(records: object, protocol: int = 3) -> bytes:
    with _struct_in_main():
        return pickle.dumps(records, protocol=protocol)


def synthetic_snake_bytes(protocol: int = 3, **kwargs: object) -> bytes:
    """A whole synthetic ``.snake`` file (see :func:`synthetic_snake_records`)."""
    return pickle_records(synthetic_snake_records(**kwargs), protocol=protocol)


def write_snake(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def write_synthetic_snake(path: Path, **kwargs: object) -> Path:
    return write_snake(path, synthetic_snake_bytes(**kwargs))


class _ExecPayload:
    """Pickles as a call of ``exec`` that would create a marker file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (exec, (f"open({str(self.marker)!r}, 'w').write('pwned')",))


def hostile_snake_bytes(marker: Path) -> bytes:
    """A pickle that looks like a log but runs code when unpickled without restrictions."""
    return pickle.dumps([("snakeConst", _ExecPayload(marker)), ("tau_Ext",)], protocol=3)


# ------------------------------------------------------------------------------ tests


def test_real_logs_parse_with_dropouts_kept(hardware_trials: Path) -> None:
    log = read_legacy_log(hardware_trials / "learned" / "forward-50445.snake")
    assert log.controller == "learned" and log.steps == 521
    assert log.tau_ext.shape == (521, 16) and log.window_states.shape == (521, 6, 7)
    missing = np.isnan(log.position).all(axis=1)
    assert missing.sum() == 28  # scalar NaN positions become three NaNs, steps are kept
    assert np.isfinite(log.position[~missing]).all()
    compliant = read_legacy_log(hardware_trials / "compliant" / "reverse-50639.snake")
    assert compliant.controller == "compliant" and compliant.dsigma is None
    assert isinstance(compliant.constants["snakeNom"], LegacyStruct)
    assert compliant.constants["snakeNom"].get("KdPrime")[0, 0] == 4.0


def test_synthetic_logs_parse_under_both_numpy_module_names(tmp_path: Path) -> None:
    data = synthetic_snake_bytes(n_steps=20, dropout=(3, 5))
    assert b"numpy._core.multiarray" in data or b"numpy.core.multiarray" in data
    legacy = data.replace(b"numpy._core.multiarray", b"numpy.core.multiarray")
    for i, blob in enumerate((data, legacy)):
        log = read_legacy_log(write_snake(tmp_path / f"s{i}.snake", blob))
        assert log.steps == 20 and np.isnan(log.position[3:5]).all()


def test_hostile_pickle_never_runs_its_payload(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    path = write_snake(tmp_path / "evil.snake", hostile_snake_bytes(marker))
    with pytest.raises(LegacyLogError, match=r"evil\.snake: refused to load global builtins\.exec"):
        read_legacy_log(path)
    assert not marker.exists()


@pytest.mark.parametrize(
    "module, name",
    [("os", "system"), ("posix", "system"), ("__main__", "Other"), ("numpy", "load")],
)
def test_every_other_global_is_refused(module: str, name: str) -> None:
    data = b"\x80\x02c" + f"{module}\n{name}\n".encode() + b"q\x00."
    with pytest.raises(LegacyLogError, match=f"refused to load global {module}.{name}"):
        load_restricted(data, "x.snake")


def test_struct_state_cannot_swap_its_class() -> None:
    # BUILD with a dict that tries to set __class__: stored as a plain field, nothing else.
    data = b"\x80\x02c__main__\nStruct\n)\x81}X\t\x00\x00\x00__class__cnumpy\nndarray\nsb."
    obj = load_restricted(data)
    assert type(obj) is LegacyStruct and obj.get("__class__") is np.ndarray


def test_truncated_garbage_and_empty_files(tmp_path: Path, hardware_trials: Path) -> None:
    real = (hardware_trials / "compliant" / "reverse-50639.snake").read_bytes()
    cases = {
        "half.snake": (real[: len(real) // 2], "truncated or not a pickle"),
        "garbage.snake": (
            bytes(np.random.default_rng(1).integers(0, 256, 4000, dtype=np.uint8)),
            "",
        ),
        "text.snake": (b"hello, this is not a pickle\n" * 20, ""),
        "empty.snake": (b"", "empty file"),
    }
    for name, (data, reason) in cases.items():
        path = write_snake(tmp_path / name, data)
        with pytest.raises(LegacyLogError) as caught:
            read_legacy_log(path)
        message = str(caught.value)
        assert message.startswith(f"{path}: ") and "\n" not in message
        assert reason in message
    with pytest.raises(LegacyLogError, match="cannot read"):
        read_legacy_log(tmp_path / "missing.snake")


@pytest.mark.parametrize(
    "content, reason",
    [
        ({"not": "a list"}, "not a .snake log"),
        ([("a, b", 1, 2), ("tau_Ext",), ()], "constant snakeConst is missing"),
    ],
)
def test_wrong_structure_is_refused(tmp_path: Path, content: object, reason: str) -> None:
    path = write_snake(tmp_path / "odd.snake", pickle.dumps(content, protocol=3))
    with pytest.raises(LegacyLogError, match=reason):
        read_legacy_log(path)


def test_wrong_shapes_are_refused(tmp_path: Path) -> None:
    records = synthetic_snake_records(n_steps=5)
    step = list(records[3])
    step[0] = step[0][:15]
    records[3] = tuple(step)
    path = write_snake(tmp_path / "short.snake", pickle_records(records))
    with pytest.raises(LegacyLogError, match="step 1 tau_Ext has 15 values, expected 16"):
        read_legacy_log(path)
    records[3] = records[3][:-1]
    path = write_snake(tmp_path / "fields.snake", pickle_records(records))
    with pytest.raises(LegacyLogError, match="step 1 is not a tuple of 10 fields"):
        read_legacy_log(path)
    records = synthetic_snake_records(n_steps=5)
    step = list(records[4])
    step[9] = np.float64(0.5)  # a scalar position that is not the NaN of a dropout
    records[4] = tuple(step)
    with pytest.raises(LegacyLogError, match="step 2 currentpos is a scalar but not NaN"):
        read_legacy_log(write_snake(tmp_path / "pos.snake", pickle_records(records)))


def test_a_huge_memo_index_is_refused_before_the_unpickler_allocates_for_it() -> None:
    """One damaged LONG_BINPUT (index 2**31) made CPython's unpickler zero a 16 GB memo table
    (the suite was OOM-killed); it is now a LegacyLogError found by parsing alone."""
    import struct

    from seasnake.common.legacy_log import LegacyLogError, load_restricted

    hostile = b"\x80\x03]r" + struct.pack("<I", 2**31) + b"."  # PROTO 3, EMPTY_LIST, LONG_BINPUT
    with pytest.raises(LegacyLogError, match="memo index 2147483648"):
        load_restricted(hostile, "hostile.snake")
    ordinary = b"\x80\x03]r" + struct.pack("<I", 7) + b"."
    assert load_restricted(ordinary) == []
