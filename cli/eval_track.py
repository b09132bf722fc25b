"""``seasnake eval-track``: trajectory tracking with an arm policy (the seed's accuracy).

Each ``--shape`` path is tracked point by point (:mod:`seasnake.common.tracking`); accuracy is the
share of points the end-effector reached within the threshold, in order. ``--policy jacobian``
is the classical reference controller; a learned policy is a checkpoint of the replay learner.
``--json`` prints ``{"env", "policy", "reward", "shapes": {SHAPE: {...}}}``.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

EXIT_BAD_INPUT = 2
ENVS = {"arm": "seasnake/ArmTrack-v0", "planar": "seasnake/PlanarArm-v0"}


def eval_track_command(
    shape: list[str] = typer.Option(
        [],
        "--shape",
        help="crown | rectangle | helix (arm); semicircle | rectangle (planar); "
        "repeatable; default: all of the arm's",
    ),
    arm: str = typer.Option("arm", "--arm", help="arm (ArmTrack-v0) or planar (PlanarArm-v0)"),
    policy: str = typer.Option(
        "jacobian", "--policy", help="'jacobian' (reference controller) or a policy checkpoint"
    ),
    reward: str = typer.Option("final", "--reward", help="the env's reward: final | original"),
    plot_dir: Path | None = typer.Option(None, "--plot-dir", help="write track-SHAPE.png here"),
    as_json: bool = typer.Option(False, "--json", help="machine-readable output"),
) -> None:
    """Track paths with an arm policy: share of path points reached within the threshold."""
    if policy != "jacobian" and not Path(policy).exists():  # before torch and pybullet load
        typer.echo(f"error: --policy {policy}: no such checkpoint file or folder", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    import gymnasium as gym

    import seasnake.common  # noqa: F401 - registers the seasnake/* ids
    from seasnake.common.tracking import SHAPES_2D, SHAPES_3D, jacobian_policy, plot_tracking, track

    def fail(message: str) -> None:
        typer.echo(f"error: {message}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)

    if arm not in ENVS:
        fail(f"--arm must be one of {', '.join(ENVS)}, got {arm!r}")
    known = SHAPES_3D if arm == "arm" else SHAPES_2D
    shapes = shape or list(known)
    for name in shapes:
        if name not in known:
            fail(f"--shape {name!r} is not a path of the {arm} arm ({', '.join(known)})")
    if reward not in ("final", "original"):
        fail(f"--reward must be final or original, got {reward!r}")
    if plot_dir is not None and not plot_dir.is_dir():
        fail(f"--plot-dir {plot_dir}: no such folder")
    env = gym.make(ENVS[arm], reward=reward).unwrapped
    env.reset(seed=0)
    if policy == "jacobian":
        act = jacobian_policy(env)
    else:
        from seasnake.common.checkpoints import CheckpointError, load_policy

        try:
            network = load_policy(Path(policy))
        except (OSError, ValueError, CheckpointError) as error:
            fail(f"--policy {policy}: {error}")
        if getattr(network.spec, "obs_dim", None) != env.observation_space.shape[0]:
            fail(f"--policy {policy}: a network for {network.spec.obs_dim} observations, not "
                 f"the {arm} arm's {env.observation_space.shape[0]}")  # fmt: skip

        def act(obs):
            return network.act(obs)

    results = {}
    for name in shapes:
        result = track(env, act, name)
        results[name] = result.to_json()
        if plot_dir is not None:
            plot_tracking(result, plot_dir / f"track-{name}.png")
    env.close()
    if as_json:
        document = {"env": ENVS[arm], "policy": policy, "reward": reward, "shapes": results}
        typer.echo(json.dumps(document, allow_nan=False))
        return
    for name, row in results.items():
        typer.echo(
            f"{name}: accuracy {row['accuracy']:.1%} ({row['reached']}/{row['points']} points), "
            f"mean final error {row['mean_final_error_m'] * 100:.1f} cm"
        )


def register(app: typer.Typer) -> None:
    """Add ``eval-track`` to the top-level command."""
    app.command("eval-track")(eval_track_command)
