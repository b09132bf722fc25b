"""``seasnake trials generate``: the simulated compliant-controller trial database.

Runs N seeded trials in worker processes and writes each one as it finishes; Ctrl-C or SIGTERM
stops the run and keeps (a properly closed database of) the trials finished so far.
"""

from __future__ import annotations

import signal
from pathlib import Path

import typer

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def generate_command(
    trials: int = typer.Option(310, "--trials", "-n", min=1, help="number of trials"),
    seconds: float = typer.Option(15.0, "--seconds", min=0.1, help="length of each trial, s"),
    workers: int = typer.Option(2, "--workers", "-j", min=1, help="worker processes"),
    seed: int = typer.Option(0, "--seed", help="run seed (same seed, same trials)"),
    out: Path = typer.Option(..., "--out", "-o", help="the MCAP trial database to write"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar, no summary"),
) -> None:
    """Run the compliant controller in N randomized simulated peg arrays (gains M, B, K drawn
    from [0.5, 5]) and store the trials (source "sim"). Progress on stderr: a bar in a
    terminal, one line per trial otherwise."""
    from seasnake.common.progress import Progress, format_number
    from seasnake.common.sim_trials import generate_trials
    from seasnake.common.trial_db import TrialDBError
    from seasnake.common.window_mdp import cycles_per_metre

    if out.exists() and out.is_dir():
        typer.echo(f"error: {out}: is a folder, expected a file path", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    scores: list[float] = []
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    written = 0
    try:
        with Progress("simulating", trials, "trial", enabled=not quiet) as progress:

            def finished(index: int, trial: object) -> None:
                score = cycles_per_metre(trial.position)  # type: ignore[attr-defined]
                scores.append(score)
                name = trial.name  # type: ignore[attr-defined]
                progress.advance(f"{name} {format_number(score, 'cycles/m')}")

            written = generate_trials(trials, seconds, workers, seed, out, on_trial=finished)
    except KeyboardInterrupt:
        typer.echo(f"interrupted: kept {len(scores)} finished trials in {out}", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    except (TrialDBError, ValueError) as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    except OSError as error:
        typer.echo(f"error: {out}: cannot write ({error.strerror or error})", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    finally:
        signal.signal(signal.SIGTERM, previous)
    if not quiet:
        import numpy as np

        finite = np.array([s for s in scores if np.isfinite(s)])
        mean = f"{finite.mean():.2f}" if finite.size else "n/a"
        typer.echo(f"wrote {written} trials to {out} (mean {mean} cycles/m)", err=True)


def register(app: typer.Typer) -> None:
    """Add ``generate`` to the ``trials`` command group."""
    app.command("generate")(generate_command)
