"""Entry point of the ``seasnake`` command; each command group lives in its own module.

Command modules keep heavy imports (torch, pybullet) inside their functions so that
``seasnake --help`` stays fast.
"""

from __future__ import annotations

import typer

from seasnake.cli import (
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
