"""User mistakes as one clear line, never a Python traceback.

Typer reports bad options itself; what it cannot see are values our settings models refuse
(pydantic ``ValidationError``: ``--namespace a/b``) and files or folders the user named that
cannot be used (``OSError``: ``--run-dir /proc/nope``). :func:`user_errors` turns those into
``error: ...`` on stderr and exit status 2 (a usage error, as typer's own). A genuine bug still
shows its traceback: only these two kinds are taken for the user's.
"""

from __future__ import annotations

import contextlib
import math
import sys
from collections.abc import Iterator

import typer
from pydantic import ValidationError

#: Settings fields whose option is not simply the field's name.
OPTION_OF_FIELD = {"zenoh_connect": "--connect", "zenoh_listen": "--listen"}


def option_name(field: object) -> str:
    """The command-line spelling of a settings field (``run_dir`` -> ``--run-dir``)."""
    text = str(field)
    return OPTION_OF_FIELD.get(text, "--" + text.replace("_", "-"))


def positive_seconds(value: float | None) -> float | None:
    """A typer callback for durations: finite and > 0 (``--timeout -1`` or ``nan`` refused)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise typer.BadParameter(f"{value:g} is not a positive number of seconds")
    return value


def describe_validation(exc: ValidationError) -> str:
    """Every refused value with the option it came from, its value and why."""
    parts = []
    for error in exc.errors():
        loc = error.get("loc", ())
        where = str(loc[0]) if loc else "value"
        given = error.get("input")
        shown = f" {given!r}" if isinstance(given, str | int | float) else ""
        parts.append(f"{option_name(where)}{shown}: {error['msg']}")
    return "; ".join(parts)


def describe_os_error(exc: OSError) -> str:
    name = exc.filename if exc.filename is not None else ""
    reason = exc.strerror or type(exc).__name__
    return f"{name}: {reason}" if name else reason


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Run a command; a refused setting or an unusable path exits 2 with one line."""
    try:
        yield
    except ValidationError as exc:
        print(f"error: {describe_validation(exc)}", file=sys.stderr)
        raise SystemExit(2) from None
    except OSError as exc:
        print(f"error: {describe_os_error(exc)}", file=sys.stderr)
        raise SystemExit(2) from None
