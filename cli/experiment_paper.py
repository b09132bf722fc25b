"""``seasnake experiment paper``: the paper's experiment, one command (stages in
``seasnake.services.experiments.paper``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from seasnake.common.settings import option
from seasnake.services.experiments.settings import QUICK, PaperSettings


def _quick(field: str) -> str:
    """A field's help with what ``--quick`` sets it to (the default is added by ``option``)."""
    text = PaperSettings.model_fields[field].description or field.replace("_", " ")
    return f"{text}; --quick: {QUICK[field]:g}"


def paper(
    out: Annotated[Path, typer.Option("--out", "-o", help="output folder (resumable)")],
    quick: Annotated[
        bool, typer.Option("--quick", help="the pipeline cut to fit a 2-core machine in minutes")
    ] = False,
    budget: Annotated[
        float | None,
        option(PaperSettings, "budget_s", "--budget", help=_quick("budget_s"), min=1.0),
    ] = None,
    sim_trials: Annotated[
        int | None, option(PaperSettings, "sim_trials", help=_quick("sim_trials"), min=1)
    ] = None,
    eval_trials: Annotated[
        int | None, option(PaperSettings, "eval_trials", help=_quick("eval_trials"), min=1)
    ] = None,
    sim_max_s: Annotated[float | None, option(PaperSettings, "sim_max_s")] = None,
    workers: Annotated[int, typer.Option(help="processes for simulation stages", min=1)] = 2,
) -> None:
    """Regenerate Sartoretti et al. (ICRA 2018): simulated trial database, calibration,
    training through the service (learner, replay, 6 offline window workers), curves, and
    Figure 4 against the compliant controller on two evaluation sets and on the robot logs.
    Every number goes to OUT/*.json, every figure to OUT/*.png; finished stages are skipped."""
    from seasnake.services.experiments.paper import run_paper

    overrides: dict[str, object] = {"workers": workers}
    if budget is not None:
        overrides["budget_s"] = budget
    if sim_trials is not None:
        overrides["sim_trials"] = sim_trials
    if sim_max_s is not None:
        overrides["sim_max_s"] = sim_max_s
    if eval_trials is not None:
        overrides["eval_trials"] = eval_trials
    if quick:
        settings = PaperSettings.quick_settings(out, **overrides)
    else:
        settings = PaperSettings.model_validate({"out": out, **overrides})
    from seasnake.common.comparison import describe

    results = run_paper(settings, echo=typer.echo)
    evaluation = results["evaluation"]
    typer.echo(f"results: {settings.out / 'results.json'}")
    for name, entry in evaluation["sets"].items():
        v = entry["verdict"]
        open_loop = entry["open_loop"]
        typer.echo(
            f"{name}: learned {entry['learned']['mean']:.2f} (var "
            f"{entry['learned']['variance']:.2f}), compliant {entry['compliant']['mean']:.2f} "
            f"(var {entry['compliant']['variance']:.2f})"
            + (f", open loop {open_loop['mean']:.2f}" if open_loop else "")
        )
        typer.echo("  " + describe("learned", v, "compliant"))
        if entry.get("vs_open_loop"):
            typer.echo("  " + describe("learned", entry["vs_open_loop"], "open loop"))
    typer.echo(
        "target (>= 24 % fewer cycles/m, smaller variance, both sets): "
        + ("reached" if evaluation["target_reached"] else "not reached")
    )


def register(app: typer.Typer) -> None:
    """Add ``seasnake experiment paper`` to ``app``."""
    app.command("paper")(paper)
