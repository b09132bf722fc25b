"""The end of a session: which checkpoint it left and how good that policy is.

Gym presets (CartPole) run a few greedy episodes of the final checkpoint; snake presets score it
(greedy) against the compliant controller and the open loop on simulated peg arrays from
identical starts (cycles per metre, lower is better), print all three with the paired comparison
of ``common/comparison.py`` ("fewer" or "more" said plainly) and draw the paper's Figure 4 next
to the checkpoints (``<run-dir>/fig4.png``). When that is not possible
the learner's recent mean return stands in, and the reason is said.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from seasnake.services.launcher.presets import EvaluationSpec

log = logging.getLogger("seasnake.launcher")


def learner_checkpoint_dir(run_dir: Path) -> Path | None:
    """Where the session's learner wrote its checkpoints: the ``checkpoint_dir`` of the
    settings it recorded at start (``<run-dir>/settings/learner.json``, flags, environment and
    defaults resolved); ``None`` when it recorded none (it never started)."""
    from seasnake.common.settings import read_effective_settings

    try:
        record = read_effective_settings(run_dir, "learner")
        value = record["settings"]["LearnerSettings"]["checkpoint_dir"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return Path(value) if value else None


def gym_returns(checkpoint: Path, env_id: str, episodes: int, seed: int = 0) -> list[float]:
    """Greedy episode returns of a checkpoint's policy on a gymnasium environment."""
    from seasnake.common.checkpoints import load_policy
    from seasnake.common.envs import make_env

    policy = load_policy(checkpoint)
    env = make_env(env_id)
    returns = []
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            total, done = 0.0, False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(policy.act(obs, greedy=True))
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
    finally:
        env.close()
    return returns


def summarize(
    checkpoint_dir: Path | None, spec: EvaluationSpec, recent_mean_return: float | None
) -> Iterator[str]:
    """Lines for the terminal, each as soon as it is known (the checkpoint line comes before
    the evaluation runs). No error ends it (a summary must not spoil a clean stop); Ctrl-C
    passes through as KeyboardInterrupt, for the caller to end the session on."""
    recent = "-" if recent_mean_return is None else f"{recent_mean_return:.1f}"
    checkpoint = None
    if checkpoint_dir is not None:
        try:
            from seasnake.common.checkpoints import latest_checkpoint

            checkpoint = latest_checkpoint(checkpoint_dir)
        except (ImportError, OSError, ValueError) as exc:
            yield f"checkpoint: cannot list {checkpoint_dir}: {exc}"
    yield f"checkpoint: {checkpoint if checkpoint else 'none saved'}"
    yield f"training episodes' recent mean return: {recent}"
    if checkpoint is None or spec.kind == "none":
        return
    yield "evaluating the final checkpoint (Ctrl-C skips it) ..."
    try:
        if spec.kind == "gym":
            returns = gym_returns(checkpoint, spec.env, spec.episodes)
            line = (
                f"evaluation: {spec.env}, {len(returns)} greedy episodes of the final policy: "
                f"mean return {np.mean(returns):.1f} (min {min(returns):.0f}, "
                f"max {max(returns):.0f})"
            )
        else:
            lines = _snake_evaluation(checkpoint, checkpoint_dir, spec)
            yield from lines[:-1]
            line = lines[-1]
    except Exception as exc:  # reported; the session still ends cleanly
        log.warning("evaluation failed", exc_info=True)
        line = f"evaluation: not available ({type(exc).__name__}: {exc})"
    yield line


def _snake_evaluation(
    checkpoint: Path, checkpoint_dir: Path | None, spec: EvaluationSpec
) -> list[str]:
    """The final policy (greedy, and sampled as the released code ran it), the compliant
    controller and the open loop on the same ``spec.trials`` simulated arrays from identical
    starts, compared array by array. The verdict line is the greedy policy's."""
    from seasnake.common.comparison import describe, paired, summary
    from seasnake.common.evaluation import COMPLIANT, OPEN_LOOP, evaluate_many

    learned, compliant, open_loop = evaluate_many(
        [checkpoint, COMPLIANT, OPEN_LOOP], trials=spec.trials, seed=spec.seed,
        seconds=spec.seconds, workers=spec.workers, names=["learned", COMPLIANT, "open loop"],
    )  # fmt: skip
    (sampled,) = evaluate_many(
        [checkpoint], trials=spec.trials, seed=spec.seed, seconds=spec.seconds,
        workers=spec.workers, names=["sampled"], greedy=False,
    )  # fmt: skip
    lines = []
    for result in (learned, sampled, compliant, open_loop):
        stats = summary(result.trials)
        lines.append(
            f"  {result.name:>9}: mean {stats['mean']:.2f}, median {stats['median']:.2f}, "
            f"var {stats['variance']:.2f} | " + " ".join(f"{v:.2f}" for v in result.trials)
        )
    vs_compliant = paired(learned.trials, compliant.trials)
    vs_open_loop = paired(learned.trials, open_loop.trials)
    lines.append("  " + describe("learned", vs_open_loop, "open loop"))
    lines.append(
        "  " + describe("learned (sampled)", paired(sampled.trials, compliant.trials), "compliant")
    )
    figure = _figure(checkpoint_dir, learned, compliant, open_loop)
    verdict = (
        f"evaluation: {spec.trials} simulated {spec.seconds:.0f}-s arrays (seed {spec.seed}), "
        f"cycles/m, lower is better: " + describe("learned", vs_compliant, "compliant")
    )
    lines.append(verdict + (f"\nfigure: {figure}" if figure is not None else ""))
    return lines


def _figure(checkpoint_dir: Path | None, *results: object) -> Path | None:
    """Figure 4 of this session's evaluation, beside its checkpoint folder (the run folder)."""
    if checkpoint_dir is None:
        return None
    from seasnake.common.evaluation import plot_results

    path = checkpoint_dir.parent / "fig4.png"
    try:
        plot_results(
            list(results), path, title="seasnake up: learned vs compliant vs open loop, simulation"
        )
    except OSError as exc:
        log.warning("cannot write %s: %s", path, exc)
        return None
    return path
