"""`seasnake experiment online --algorithm ppo` in miniature: a finished paper run of real parts,
two PPO iterations from its offline checkpoint (real worker processes, real PyBullet), the
selected policy scored on sets A and B against the run's own scores, the curves drawn."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from paper_run import EVAL_TRIALS, finished_paper_run
from typer.testing import CliRunner

from seasnake.cli.app import app
from seasnake.common.checkpoints import load_policy
from seasnake.common.evaluation import evaluation_seeds
from seasnake.services.experiments.online import offline_checkpoint
from seasnake.services.experiments.online_ppo import CURVES, run_online_ppo
from seasnake.services.learner.ppo_windows import PPOSettings

TINY = PPOSettings(
    iterations=2, episodes_per_iteration=2, episode_seconds=2.0, workers=2,
    critic_warmup_iterations=1, validate_every=2, validation_arrays=1,
)  # fmt: skip


def _actor(path: Path) -> list[torch.Tensor]:
    model = load_policy(path)
    return [p.detach().clone() for p in model.actor.parameters()]  # type: ignore[union-attr]


def _critic(path: Path) -> list[torch.Tensor]:
    model = load_policy(path)
    return [p.detach().clone() for p in model.critic.parameters()]  # type: ignore[union-attr]


def _same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.timeout(900)  # real worker processes on a busy 2-core machine
def test_ppo_starts_from_the_offline_policy_and_scores_both_sets(tmp_path: Path) -> None:
    run = finished_paper_run(tmp_path / "paper")
    out = tmp_path / "online"
    lines: list[str] = []
    document = run_online_ppo(run, out, TINY, workers=2, echo=lines.append)

    # it started from the offline checkpoint: iteration 1 (critic warm-up) kept its actor and
    # moved its critic; iteration 2 (the first policy step) moved the actor
    offline = offline_checkpoint(run)
    checkpoints = out / "ppo" / "checkpoints"
    first, second = checkpoints / "learner-000000000001.pt", checkpoints / "learner-000000000002.pt"
    assert _same(_actor(first), _actor(offline))
    assert not _same(_critic(first), _critic(offline))
    assert not _same(_actor(second), _actor(offline))
    assert document["training"]["best_iteration"] == 2
    assert document["ppo"]["select_by"] == "sampled"

    # both sets, greedy and sampled, on the run's own arrays, paired with what the run has
    sets = document["sets"]
    assert set(sets) == {"set_a", "set_b"}
    paper = json.loads((run / "evaluation.json").read_text())["sets"]["set_a"]
    assert sets["set_a"]["arena_seeds"] == paper["arena_seeds"] == evaluation_seeds(0, EVAL_TRIALS)
    assert sets["set_b"]["arena_seeds"] == evaluation_seeds(20261215, EVAL_TRIALS)
    for mode in ("greedy", "sampled"):
        for name in ("set_a", "set_b"):
            assert sets[name][mode]["mean"] > 0
        assert sets["set_a"][f"{mode}_vs_compliant"]["n"] == EVAL_TRIALS
    assert sets["set_a"]["greedy_vs_offline"]["n"] == EVAL_TRIALS  # the run scored greedy only
    assert "sampled_vs_offline" not in sets["set_a"]
    assert not any(k.startswith("greedy_vs") for k in sets["set_b"])  # the run has no set B

    # the curves: the figure, and TensorBoard scalars equal to progress.jsonl's
    assert (out / "online-ppo.png").stat().st_size > 10_000
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(out / "tensorboard"))
    events.Reload()
    rows = [json.loads(line) for line in (out / "ppo" / "progress.jsonl").read_text().splitlines()]
    values = [e.value for e in events.Scalars(CURVES["value_loss"])]
    assert values == pytest.approx([r["value_loss"] for r in rows], rel=1e-6)
    assert [e.step for e in events.Scalars(CURVES["validation_sampled_mean"])] == [2]

    # a second call resumes: both stages are skipped, the numbers are the same
    again: list[str] = []
    assert run_online_ppo(run, out, TINY, workers=2, echo=again.append)["sets"] == sets
    assert sum("done before" in line for line in again) == 2
    with pytest.raises(ValueError, match="another source"):  # another seed: not resumed
        run_online_ppo(run, out, TINY.model_copy(update={"seed": 1}), workers=2)


def test_too_few_iterations_to_validate_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="at least 2 are needed"):
        run_online_ppo(tmp_path, tmp_path / "o", TINY.model_copy(update={"iterations": 1}))


def test_cli_offers_the_algorithm_and_its_iterations() -> None:
    result = CliRunner().invoke(app, ["experiment", "online", "--help"])
    assert result.exit_code == 0, result.output
    for option in ("--algorithm", "--start", "--iterations", "--seed", "--budget"):
        assert option in result.output
