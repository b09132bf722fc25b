"""Reader of the robot's legacy ``.snake`` logs (Python pickles), through a restricted unpickler.

A pickle can run any code its author wants, so the unpickler resolves only the globals these
files actually use: ``__main__.Struct`` (mapped to :class:`LegacyStruct`, a plain attribute bag)
and numpy's array-reconstruction globals (``numpy.dtype``, ``numpy.ndarray``,
``numpy.core.multiarray._reconstruct`` and ``.scalar``, also under numpy 2's ``numpy._core``).
Every other global is refused before it is looked up. A truncated, garbage, hostile or
wrong-shaped file raises :class:`LegacyLogError` with one line naming the file and the reason.

The file holds a list: a (names, *values) tuple of the run's constants (their values at the end
of the run), a (header,) tuple of the per-step field names, then one tuple per control step
(see ``hardware-logs.md``). :func:`read_legacy_log` turns that into validated arrays.
"""

from __future__ import annotations

import io
import math
import pickle
import pickletools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy._core import multiarray as _multiarray

COMPLIANT_FIELDS = (
    "tau_Ext",
    "tau_Applied",
    "snakeNom",
    "snakeCompl",
    "windows",
    "commanded_angles",
    "current_time",
    "reward",
    "oldpos",
    "currentpos",
)
LEARNED_EXTRA_FIELDS = ("dsigmaD", "thread_feedback")
N_MODULES = 16
N_WINDOWS = 6
STATE_SIZE = 7
MAX_FILE_BYTES = 512 * 1024 * 1024


class LegacyLogError(ValueError):
    """A ``.snake`` file that cannot be read; the message is one line: ``<file>: <reason>``."""

    def __init__(self, path: Path | str, reason: str) -> None:
        self.path = str(path)
        self.reason = " ".join(str(reason).split())
        super().__init__(f"{self.path}: {self.reason}")


class LegacyStruct:
    """Harmless stand-in for the robot code's ``__main__.Struct`` (attributes only)."""

    def __init__(self) -> None:
        self.fields: dict[str, Any] = {}

    def __setstate__(self, state: Any) -> None:
        if not isinstance(state, dict) or not all(isinstance(k, str) for k in state):
            raise pickle.UnpicklingError("Struct state is not a dict of attributes")
        self.fields = dict(state)

    def get(self, name: str, default: Any = None) -> Any:
        # A pickle may create the object without calling __init__ or __setstate__.
        return vars(self).get("fields", {}).get(name, default)


_ALLOWED_GLOBALS: dict[tuple[str, str], Any] = {
    ("__main__", "Struct"): LegacyStruct,
    ("numpy", "dtype"): np.dtype,
    ("numpy", "ndarray"): np.ndarray,
}
for _module in ("numpy.core.multiarray", "numpy._core.multiarray"):
    _ALLOWED_GLOBALS[(_module, "_reconstruct")] = _multiarray._reconstruct
    _ALLOWED_GLOBALS[(_module, "scalar")] = _multiarray.scalar


class _RefusedGlobal(pickle.UnpicklingError):
    pass


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickler that resolves only :data:`_ALLOWED_GLOBALS`; anything else is refused."""

    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise _RefusedGlobal(
                f"refused to load global {module}.{name} (only __main__.Struct and numpy arrays "
                "are allowed in a .snake log)"
            ) from None

    def persistent_load(self, pid: Any) -> Any:
        raise _RefusedGlobal("refused a persistent reference (not allowed in a .snake log)")


#: Largest memo index a log may use. CPython's unpickler grows its memo table to a PUT's index
#: (and zeroes it) before anything else is checked, so one damaged ``LONG_BINPUT`` of 2**31
#: asks for 16 GB; the real logs use a few thousand entries.
MAX_MEMO_INDEX = 1_000_000
_PUT_OPCODES = frozenset({"PUT", "BINPUT", "LONG_BINPUT"})


def _check_memo_indices(data: bytes, path: Path | str) -> None:
    """Refuse a pickle whose memo indices would make the unpickler allocate without bound
    (``pickletools.genops`` only parses; it runs nothing and allocates no memo)."""
    try:
        for opcode, arg, _ in pickletools.genops(data):
            if opcode.name in _PUT_OPCODES and int(arg) > MAX_MEMO_INDEX:
                raise LegacyLogError(path, f"memo index {arg} is beyond any real log (damaged)")
    except LegacyLogError:
        raise
    except Exception as error:  # genops raises ValueError and friends on any damage
        raise LegacyLogError(path, f"truncated or not a pickle ({error})") from None


def load_restricted(data: bytes, path: Path | str = "<bytes>") -> Any:
    """Unpickle ``data`` with the restricted unpickler (latin1 for Python 2-era numpy), after
    :func:`_check_memo_indices`."""
    _check_memo_indices(data, path)
    try:
        return RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except _RefusedGlobal as error:
        raise LegacyLogError(path, str(error)) from None
    except (EOFError, pickle.UnpicklingError) as error:
        reason = f"truncated or not a pickle ({error or 'unexpected end of data'})"
        raise LegacyLogError(path, reason) from None
    except (
        ValueError,
        TypeError,
        AttributeError,
        IndexError,
        KeyError,
        OverflowError,
        MemoryError,
        UnicodeDecodeError,
        RecursionError,
    ) as error:
        raise LegacyLogError(path, f"corrupt pickle ({type(error).__name__}: {error})") from None


@dataclass
class LegacyLog:
    """The validated content of one ``.snake`` file (n control steps)."""

    path: Path
    controller: str  # "compliant" or "learned"
    fields: tuple[str, ...]
    constants: dict[str, Any]
    tau_ext: np.ndarray  # (n, 16)
    tau_applied: np.ndarray  # (n, 12), the logged shape force F
    commanded_angles: np.ndarray  # (n, 16)
    current_time: np.ndarray  # (n,), seconds the step's computation took
    reward: np.ndarray  # (n,), the robot's online reward
    position: np.ndarray  # (n, 3), NaN rows: motion capture lost
    dsigma: np.ndarray | None = None  # (n, 12), learned runs: applied increments
    window_states: np.ndarray | None = None  # (n, 6, 7), learned runs
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return int(self.tau_ext.shape[0])


def _vector(value: Any, size: int, what: str, path: Path) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise LegacyLogError(path, f"{what} is not numeric ({type(value).__name__})") from error
    if array.size != size:
        raise LegacyLogError(path, f"{what} has {array.size} values, expected {size}")
    return array.reshape(size)


def _position(value: Any, what: str, path: Path) -> np.ndarray:
    if np.ndim(value) == 0:
        try:
            scalar = float(value)
        except (TypeError, ValueError) as error:
            raise LegacyLogError(path, f"{what} is not numeric") from error
        if not math.isnan(scalar):
            raise LegacyLogError(path, f"{what} is a scalar but not NaN")
        return np.full(3, np.nan)
    return _vector(value, 3, what, path)


def _constants(head: Any, path: Path) -> dict[str, Any]:
    if not isinstance(head, tuple) or not head or not isinstance(head[0], str):
        raise LegacyLogError(path, "first record is not the (names, values...) constants tuple")
    names = [n.strip() for n in head[0].split(",")]
    if len(names) != len(head) - 1:
        raise LegacyLogError(path, f"{len(names)} constant names for {len(head) - 1} values")
    constants = dict(zip(names, head[1:], strict=True))
    for required in ("snakeConst", "windows", "snakeCompl", "snakeNom"):
        if not isinstance(constants.get(required), LegacyStruct):
            raise LegacyLogError(path, f"constant {required} is missing or not a Struct")
    return constants


def parse_log(content: Any, path: Path) -> LegacyLog:
    """Validate the unpickled list and convert its steps to arrays."""
    if not isinstance(content, list) or len(content) < 3:
        raise LegacyLogError(path, "not a .snake log (expected a list of constants, header, steps)")
    constants = _constants(content[0], path)
    header = content[1]
    if not (isinstance(header, tuple) and len(header) == 1 and isinstance(header[0], str)):
        raise LegacyLogError(path, "second record is not the (header,) tuple")
    fields = tuple(n.strip() for n in header[0].split(","))
    missing = [f for f in COMPLIANT_FIELDS if f not in fields]
    if missing:
        raise LegacyLogError(path, f"header lacks {', '.join(missing)}")
    learned = all(f in fields for f in LEARNED_EXTRA_FIELDS)
    rows = content[2:]
    n = len(rows)
    tau = np.empty((n, N_MODULES))
    applied = np.empty((n, 2 * N_WINDOWS))
    angles = np.empty((n, N_MODULES))
    current_time = np.empty(n)
    reward = np.empty(n)
    position = np.empty((n, 3))
    dsigma = np.empty((n, 2 * N_WINDOWS)) if learned else None
    states = np.empty((n, N_WINDOWS, STATE_SIZE)) if learned else None
    column = {name: i for i, name in enumerate(fields)}
    for k, row in enumerate(rows):
        if not isinstance(row, tuple) or len(row) != len(fields):
            raise LegacyLogError(path, f"step {k} is not a tuple of {len(fields)} fields")
        at = f"step {k}"
        tau[k] = _vector(row[column["tau_Ext"]], N_MODULES, f"{at} tau_Ext", path)
        applied[k] = _vector(row[column["tau_Applied"]], 2 * N_WINDOWS, f"{at} tau_Applied", path)
        angles[k] = _vector(row[column["commanded_angles"]], N_MODULES, f"{at} angles", path)
        current_time[k] = _vector(row[column["current_time"]], 1, f"{at} current_time", path)[0]
        reward[k] = _vector(row[column["reward"]], 1, f"{at} reward", path)[0]
        position[k] = _position(row[column["currentpos"]], f"{at} currentpos", path)
        if learned:
            dsigma[k] = _vector(row[column["dsigmaD"]], 2 * N_WINDOWS, f"{at} dsigmaD", path)
            feedback = row[column["thread_feedback"]]
            if not isinstance(feedback, list | tuple) or len(feedback) != N_WINDOWS:
                raise LegacyLogError(path, f"{at} thread_feedback is not {N_WINDOWS} entries")
            for j, entry in enumerate(feedback):
                if not isinstance(entry, dict) or "state" not in entry:
                    raise LegacyLogError(path, f"{at} thread_feedback[{j}] has no state")
                states[k, j] = _vector(entry["state"], STATE_SIZE, f"{at} state {j}", path)
    for name, array in (("tau_Ext", tau), ("tau_Applied", applied), ("angles", angles)):
        if not np.isfinite(array).all():
            raise LegacyLogError(path, f"{name} contains non-finite values")
    position[np.isnan(position).any(axis=1)] = np.nan
    extra = {
        key: constants[key]
        for key in ("dt", "GLOBAL_EP", "fakedt")
        if isinstance(constants.get(key), int | float)
    }
    return LegacyLog(
        path=path,
        controller="learned" if learned else "compliant",
        fields=fields,
        constants=constants,
        tau_ext=tau,
        tau_applied=applied,
        commanded_angles=angles,
        current_time=current_time,
        reward=reward,
        position=position,
        dsigma=dsigma,
        window_states=states,
        extra=extra,
    )


def read_legacy_log(path: Path | str) -> LegacyLog:
    """Read and validate one ``.snake`` file; raises :class:`LegacyLogError` on any problem."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise LegacyLogError(path, f"file is too large ({size} bytes)")
        data = path.read_bytes()
    except OSError as error:
        raise LegacyLogError(path, f"cannot read ({error.strerror or error})") from None
    if not data:
        raise LegacyLogError(path, "empty file")
    return parse_log(load_restricted(data, path), path)
