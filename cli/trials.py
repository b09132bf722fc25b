"""``seasnake trials ...``: the trial database (import, info, score, episode)."""

from __future__ import annotations

import typer

app = typer.Typer(
    help="Robot trial databases (MCAP): import, inspect, score, cut episodes.", no_args_is_help=True
)
