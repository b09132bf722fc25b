"""Progress of long work: a rich bar in a terminal, one plain line per finished unit when piped.

::

    with Progress("eval compliant", total=15, unit="trial") as progress:
        for ...:
            progress.advance(f"{score:.2f} cycles/m")

In a terminal (stderr is a TTY) a bar with the count, elapsed and remaining time is drawn on
stderr and cleared at the end; otherwise each :meth:`Progress.advance` writes one line such as
``eval compliant: trial 2/15, 3.41 cycles/m (18.2 s, about 4 min 2 s left)`` through ``echo``
(stderr by default), so logs and CI show progress too. Numbers are formatted with units by
:func:`format_seconds` and :func:`format_number`, never as 16-digit floats.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import Any


def format_seconds(seconds: float) -> str:
    """``4.25`` -> ``4.2 s``, ``286`` -> ``4 min 46 s``, ``5400`` -> ``1 h 30 min``."""
    if not math.isfinite(seconds):
        return "-"
    if seconds < 60:
        return f"{seconds:.1f} s"
    whole = round(seconds)
    if whole < 3600:
        return f"{whole // 60} min {whole % 60} s"
    return f"{whole // 3600} h {whole % 3600 // 60} min"


def format_number(value: Any, unit: str = "", digits: int = 3) -> str:
    """A number for people: ``digits`` significant digits, thousands as ``12,345``, with its
    unit (``format_number(41.23456, "/s")`` -> ``41.2/s``); ``None`` and NaN as ``-``."""
    if value is None or isinstance(value, bool):
        return "-" if value is None else str(value)
    if not isinstance(value, int | float) or not math.isfinite(value):
        return "-" if isinstance(value, float) else str(value)
    if isinstance(value, int) or (abs(value) >= 10**digits and float(value).is_integer()):
        text = f"{int(value):,}"
    elif abs(value) >= 10**digits:
        text = f"{value:,.0f}"
    else:
        text = f"{value:.{digits}g}"
    if unit and not unit.startswith("/"):
        return f"{text} {unit}"
    return text + unit


def _stderr_line(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class Progress:
    """Progress over ``total`` units (see the module docstring). ``enabled=False``: silent."""

    def __init__(
        self,
        description: str,
        total: int,
        unit: str = "item",
        *,
        echo: Callable[[str], None] | None = None,
        enabled: bool = True,
        terminal: bool | None = None,
    ) -> None:
        self.description = description
        self.total = max(0, int(total))
        self.unit = unit
        self.done = 0
        self.enabled = enabled
        self._echo = echo or _stderr_line
        self._bar: Any = None
        self._task: Any = None
        self._terminal = sys.stderr.isatty() if terminal is None else terminal
        self._started = time.monotonic()

    def __enter__(self) -> Progress:
        self._started = time.monotonic()
        if self.enabled and self._terminal:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as Bar

            self._bar = Bar(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn(self.unit + "s"),
                TimeElapsedColumn(),
                TextColumn("left"),
                TimeRemainingColumn(),
                TextColumn("{task.fields[detail]}"),
                console=Console(stderr=True),
                transient=True,
            )
            self._bar.__enter__()
            self._task = self._bar.add_task(self.description, total=self.total, detail="")
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)
            self._bar = None

    def advance(self, detail: str = "") -> None:
        """One more unit finished; ``detail`` says something about it (its score, its name)."""
        self.done += 1
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(self._task, advance=1, detail=detail)
            return
        elapsed = time.monotonic() - self._started
        timing = format_seconds(elapsed)
        if 0 < self.done < self.total:
            left = elapsed / self.done * (self.total - self.done)
            timing += f", about {format_seconds(left)} left"
        shown = f", {detail}" if detail else ""
        self._echo(f"{self.description}: {self.unit} {self.done}/{self.total}{shown} ({timing})")
