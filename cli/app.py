"""Entry point of the ``seasnake`` command; each command group lives in its own module.

Command modules keep heavy imports (torch, pybullet) inside their functions so that
``seasnake --help`` stays fast.
"""

from __future__ import annotations

import os
import shutil

# Typer's rich help cuts words that do not fit its table cells ("SEASNAKE_LEARNER_KI…") in a
# narrow terminal, and draws boxes into pipes; below 120 columns (a pipe counts as $COLUMNS or
# 80) the plain click help, which wraps whole words, is used. TYPER_USE_RICH=1 or 0 decides.
_PLAIN_HELP = "TYPER_USE_RICH" not in os.environ and shutil.get_terminal_size().columns < 120
if _PLAIN_HELP:
    os.environ["TYPER_USE_RICH"] = "0"  # read once, when typer is imported
import typer  # noqa: E402

if _PLAIN_HELP:
    del os.environ["TYPER_USE_RICH"]  # not inherited by the processes a command starts

from seasnake.cli import (  # noqa: E402
    actor,
    certs,
    eval_track,
    evaluate,
    experiment,
    export,
    learner,
    replay,
    router,
    status,
    trials,
    trials_generate,
    up,
)

app = typer.Typer(
    name="seasnake",
    help="Distributed A3C training of decentralized snake-robot locomotion.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
app.add_typer(trials.app, name="trials")
trials_generate.register(trials.app)
evaluate.register(app)
eval_track.register(app)
export.register(app)
learner.register(app)
status.register(app)
replay.register(app)
actor.register(app)
up.register(app)
certs.register(app)
router.register(app)
app.add_typer(experiment.app, name="experiment")


def main() -> None:
    from seasnake.cli.errors import user_errors

    with user_errors():
        app()


if __name__ == "__main__":
    main()
