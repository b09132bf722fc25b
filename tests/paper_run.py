"""A finished `seasnake experiment paper` run in miniature, made of real parts: what the online
experiments (`experiment online`, both algorithms) read from one."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import torch

from seasnake.common.checkpoints import checkpoint_name, save_checkpoint
from seasnake.common.comparison import summary as _stats
from seasnake.common.evaluation import evaluate_many
from seasnake.common.model import ActorCritic, window_policy_spec
from seasnake.common.sim_trials import run_compliant_trial, trial_seed
from seasnake.common.trial_db import TrialWriter
from seasnake.deploy import TRIAL_DB
from seasnake.services.experiments.settings import PaperSettings
from seasnake.services.experiments.stages import write_json

OFFLINE_VERSION = 37
EVAL_TRIALS, EVAL_SECONDS = 1, 4.0


def finished_paper_run(run: Path) -> Path:
    """The files `experiment paper` leaves that the online experiment reads, made the same way
    (only smaller): databases, a learner checkpoint, set A's compliant and offline scores."""
    settings = PaperSettings(
        out=run, workers=1, sim_trials=1, sim_seconds=2.0, eval_trials=EVAL_TRIALS,
        eval_seconds=EVAL_SECONDS,
    )  # fmt: skip
    write_json(run / "settings.json", json.loads(settings.model_dump_json()))
    (run / "db").mkdir(parents=True)
    shutil.copyfile(TRIAL_DB, run / "db" / "hardware.mcap")
    with TrialWriter(run / "db" / "sim.mcap") as writer:
        writer.add(run_compliant_trial(trial_seed(1, 0), 2.0, name="sim-1-0000"))
    torch.manual_seed(0)
    checkpoint = save_checkpoint(
        run / "training" / "checkpoints" / checkpoint_name(OFFLINE_VERSION),
        model=ActorCritic(window_policy_spec()), optimizer=None, version=OFFLINE_VERSION,
        counters={"applied": OFFLINE_VERSION},
    )  # fmt: skip
    offline, compliant = evaluate_many(
        [checkpoint, "compliant"], trials=EVAL_TRIALS, seed=settings.eval_seed,
        seconds=EVAL_SECONDS,
    )  # fmt: skip
    set_a_compliant = {"compliant": _stats(compliant.trials)}
    write_json(run / "calibration.json", {"sets": {"set_a": set_a_compliant}})
    write_json(
        run / "evaluation.json",
        {
            "checkpoint": str(checkpoint),
            "sets": {
                "set_a": {"arena_seeds": offline.arena_seeds, "learned": _stats(offline.trials)}
            },
        },
    )
    return run
