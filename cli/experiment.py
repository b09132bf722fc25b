"""``seasnake experiment NAME``: regenerate a published experiment end to end, one command each.

Each experiment lives in its own module and adds its command to :data:`app` through its
``register`` function, so this file only lists them.
"""

from __future__ import annotations

import typer

from seasnake.cli import (
    experiment_ablations,
    experiment_online,
    experiment_paper,
    experiment_qlearning,
)

app = typer.Typer(
    help="Regenerate an experiment (stages, JSON results and PNG figures) through the service.",
    no_args_is_help=True,
)
experiment_paper.register(app)
experiment_qlearning.register(app)
experiment_ablations.register(app)
experiment_online.register(app)
