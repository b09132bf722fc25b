"""The evaluation: seeded arrays, identical starts for every controller, the CLI and its plot."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from processes import REPO

from seasnake.common.envs.snake_windows import SnakeWindowsEnv
from seasnake.common.evaluation import evaluate, evaluation_seeds
from seasnake.common.model import ActorCritic, window_policy_spec
from seasnake.common.sim_trials import run_compliant_trial


def test_every_controller_starts_identically_in_the_same_arrays() -> None:
    seeds = evaluation_seeds(3, 2)
    assert seeds == evaluation_seeds(3, 2) and seeds != evaluation_seeds(4, 2)
    env = SnakeWindowsEnv(episode_seconds=0.2)
    _, info = env.reset(options={"arena_seed": seeds[0]})
    env.close()
    trial = run_compliant_trial(seeds[0], seconds=0.2, randomize_gains=False)
    np.testing.assert_array_equal(info["position"], trial.position[0])


def test_compliant_and_learned_policy_scores(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = ActorCritic(window_policy_spec())
    compliant = evaluate("compliant", trials=2, seed=1, seconds=4.0)
    learned = evaluate(model, trials=2, seed=1, seconds=4.0)
    assert compliant.arena_seeds == learned.arena_seeds
    for result in (compliant, learned):
        assert len(result.trials) == 2 and all(math.isfinite(v) and v > 0 for v in result.trials)
        assert result.mean == np.mean(result.trials)
        assert result.variance == np.var(result.trials)
    assert evaluate("compliant", trials=2, seed=1, seconds=4.0).trials == compliant.trials


def run_eval(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "eval", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_cli_eval_json_compare_plot_and_progress_in_a_pipe(tmp_path: Path) -> None:
    """A checkpoint folder's row is named by its learner version; piped, stderr has one
    progress line per trial and controller, with the trial's score in cycles/m."""
    import re

    from seasnake.common.checkpoints import checkpoint_name, save_checkpoint

    model = ActorCritic(window_policy_spec())
    folder = tmp_path / "checkpoints"
    for version in (3, 7):
        save_checkpoint(
            folder / checkpoint_name(version), model=model, optimizer=None, version=version
        )
    plot = tmp_path / "figure4.png"
    result = run_eval(
        "--policy",
        str(folder),
        "--compare",
        "compliant",
        "--trials",
        "2",
        "--seconds",
        "4",
        "--seed",
        "2",
        "--json",
        "--plot",
        str(plot),
        "--sample",
    )
    assert result.returncode == 0, result.stderr
    controllers = json.loads(result.stdout)["controllers"]
    assert list(controllers) == ["learned v7", "compliant"]
    for entry in controllers.values():
        assert len(entry["trials"]) == 2
        assert all(v is not None and v > 0 for v in entry["trials"])
        assert entry["mean"] > 0 and entry["variance"] >= 0
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = [line for line in result.stderr.splitlines() if not line.startswith("pybullet")]
    pattern = re.compile(r"^eval (.+): trial (\d)/2, (\d+\.?\d*) cycles/m \((\d+\.\d s|\d+ min)")
    matched = [pattern.match(line) for line in lines]
    assert all(matched), lines
    assert [(m.group(1), m.group(2)) for m in matched] == [
        ("learned v7", "1"), ("learned v7", "2"), ("compliant", "1"), ("compliant", "2"),
    ]  # fmt: skip
    shown = [float(m.group(3)) for m in matched]
    scores = controllers["learned v7"]["trials"] + controllers["compliant"]["trials"]
    assert shown == pytest.approx(scores, rel=5e-3)  # 3 significant digits
    assert "about" in lines[0] and "left" in lines[0]  # a time estimate while work remains


def test_cli_eval_open_loop_sampled_too_and_paired_comparisons(tmp_path: Path) -> None:
    from seasnake.common.checkpoints import save_checkpoint

    torch.manual_seed(0)
    checkpoint = save_checkpoint(
        tmp_path / "policy.pt", model=ActorCritic(window_policy_spec()), optimizer=None,
        version=1, counters={},
    )  # fmt: skip
    result = run_eval(
        "--policy", str(checkpoint), "--compare", "compliant", "--compare", "open-loop",
        "--sampled-too", "--trials", "2", "--seconds", "4", "--seed", "3", "--json",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    controllers = document["controllers"]
    assert list(controllers) == ["policy.pt (greedy)", "policy.pt (sampled)", "compliant",
                                 "open-loop"]  # fmt: skip
    for entry in controllers.values():
        assert len(entry["trials"]) == 2 and entry["median"] > 0
    comparisons = document["comparisons"]
    assert set(comparisons) == {"policy.pt (sampled)", "compliant", "open-loop"}
    greedy = controllers["policy.pt (greedy)"]["trials"]
    for name, comparison in comparisons.items():
        other = controllers[name]["trials"]
        assert comparison["ratio"] == pytest.approx(sum(greedy) / sum(other))
        assert comparison["n"] == 2 and comparison["wilcoxon_p"] is None  # under 6 pairs
    # the open loop is every window choosing "no change": the same run as the env's action 4
    direct = evaluate("open-loop", trials=2, seed=3, seconds=4.0)
    assert controllers["open-loop"]["trials"] == pytest.approx(direct.trials)


def test_cli_eval_compliant_three_trials_and_bad_checkpoint(tmp_path: Path) -> None:
    result = run_eval("--policy", "compliant", "--trials", "3", "--seconds", "4", "--json")
    assert result.returncode == 0, result.stderr
    trials = json.loads(result.stdout)["controllers"]["compliant"]["trials"]
    assert len(trials) == 3 and all(math.isfinite(v) and v > 0 for v in trials)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    failed = run_eval("--policy", str(bad), "--trials", "1", "--seconds", "4")
    assert failed.returncode == 2 and "error:" in failed.stderr
    assert "Traceback" not in failed.stderr
    missing = run_eval("--policy", str(tmp_path / "nope.pt"), "--trials", "1")
    assert missing.returncode == 2 and "no such checkpoint" in missing.stderr


def test_a_policy_trained_on_another_environment_is_a_clear_error(tmp_path: Path) -> None:
    """A CartPole checkpoint (4 inputs, 2 actions) cannot drive the snake's windows: a one-line
    error naming the mismatch (exit 2), not a reshape RuntimeError from inside the rollout."""
    from seasnake.common.checkpoints import save_checkpoint
    from seasnake.common.model import ModelSpec

    cartpole = ActorCritic(ModelSpec(obs_dim=4, action_kind="discrete", n_actions=2))
    with pytest.raises(ValueError, match="does not fit seasnake/SnakeWindows-v0"):
        evaluate(cartpole, trials=1, seconds=4.0)
    checkpoint = save_checkpoint(
        tmp_path / "cartpole.pt", model=cartpole, optimizer=None, version=1, counters={}
    )
    failed = run_eval("--policy", str(checkpoint), "--trials", "1", "--seconds", "4")
    assert failed.returncode == 2, failed.stderr
    assert "does not fit" in failed.stderr and "Traceback" not in failed.stderr


def test_a_checkpoint_folder_evaluates_its_newest_checkpoint(tmp_path: Path) -> None:
    """The README's ``seasnake eval --policy runs/<time>/checkpoints``: the folder's newest
    checkpoint is scored (it used to be "no such checkpoint")."""
    from seasnake.common.checkpoints import checkpoint_name, save_checkpoint

    torch.manual_seed(0)
    model = ActorCritic(window_policy_spec())
    folder = tmp_path / "checkpoints"
    for version in (1, 2):
        save_checkpoint(
            folder / checkpoint_name(version), model=model, optimizer=None, version=version
        )
    result = evaluate(folder, trials=1, seed=1, seconds=4.0)
    assert result.name == checkpoint_name(2)
    assert result.trials == evaluate(model, trials=1, seed=1, seconds=4.0).trials
    empty = tmp_path / "empty"
    empty.mkdir()
    failed = run_eval("--policy", str(empty), "--trials", "1", "--seconds", "4")
    assert failed.returncode == 2 and "no such checkpoint" in failed.stderr


def test_a_plot_path_in_a_missing_folder_is_refused_up_front(tmp_path: Path) -> None:
    """Checked before the simulations, not a FileNotFoundError traceback after them."""
    plot = tmp_path / "missing" / "figure4.png"
    failed = run_eval("--trials", "1", "--seconds", "4", "--plot", str(plot))
    assert failed.returncode == 2, failed.stderr
    assert "no folder" in failed.stderr and "Traceback" not in failed.stderr
    assert not plot.parent.exists()
