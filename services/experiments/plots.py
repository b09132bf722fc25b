"""The experiments' figures, one function each, drawn from the documents the stages wrote (so a
figure can be drawn again from a finished run without running anything)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np


def _pyplot() -> Any:
    """matplotlib's pyplot on the file-only Agg backend (no display on a server)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


#: the lateral joints' columns of tau_ext: joints 1, 3, ..., 15 (0-based columns 0, 2, ...)
LATERAL = slice(0, 16, 2)


def calibration_figure(
    document: dict[str, Any], path: Path, hardware_db: Path, lateral_sim: list[np.ndarray]
) -> None:
    """Before training: set A's compliant and open-loop trials, the means of the robot's and
    the simulation's compliant runs, and lateral |tau_ext| of the robot against the simulation."""
    plt = _pyplot()

    from seasnake.common.trial_db import read_trials

    set_a = document["sets"]["set_a"]
    fig, (ax_trials, ax_means, ax_tau) = plt.subplots(
        1, 3, figsize=(14, 3.8), gridspec_kw={"width_ratios": [3, 1.4, 1.6]}
    )
    n = len(set_a["compliant"]["trials"])
    x = np.arange(n)
    for k, (label, key) in enumerate((("compliant", "compliant"), ("open loop", "open_loop"))):
        values = np.nan_to_num(np.array(set_a[key]["trials"], dtype=float), nan=0.0)
        ax_trials.bar(x + 0.4 * k, values, width=0.4, label=label)
    ax_trials.set_xticks(x + 0.2, [str(i + 1) for i in range(n)])
    ax_trials.set_xlabel("trial (evaluation set A, simulation)")
    ax_trials.set_ylabel("cycles per metre (lower is better)")
    ax_trials.legend()
    groups = [
        ("robot\ncompliant", document["hardware_compliant"]),
        ("sim\ncompliant", set_a["compliant"]),
        ("sim\nopen loop", set_a["open_loop"]),
    ]
    for k, (_label, stats) in enumerate(groups):
        ax_means.bar([k], [stats["mean"]], yerr=[math.sqrt(stats["variance"])], capsize=4)
    ax_means.set_xticks(range(len(groups)), [g[0] for g in groups])
    ax_means.set_title("mean ± std")
    robot = [
        np.asarray(t.tau_ext)[:, LATERAL].ravel()
        for t in read_trials(hardware_db)
        if t.controller == "compliant"
    ]
    bins = np.linspace(0, 6, 61)
    ax_tau.hist(np.abs(np.concatenate(robot)), bins=bins, density=True, alpha=0.6, label="robot")
    ax_tau.hist(np.abs(np.concatenate(lateral_sim)), bins=bins, density=True, alpha=0.6,
                label="sim")  # fmt: skip
    ax_tau.set_xlabel("lateral |tau_ext| (N m), compliant")
    ax_tau.set_yscale("log")
    ax_tau.legend()
    fig.suptitle("calibration before training: compliant vs open-loop gait, robot vs simulation")
    _save(fig, path)


def curves_figure(document: dict[str, Any], path: Path) -> None:
    """The learner's losses and entropy, and the validation curve against the controllers."""
    plt = _pyplot()
    from matplotlib.ticker import FuncFormatter

    scalars = document["scalars"]
    panels = [("loss/policy", "policy loss"), ("loss/value", "value loss"),
              ("loss/entropy", "entropy")]  # fmt: skip
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.4))
    for ax, (tag, label) in zip(axes[:3], panels, strict=True):
        rows = scalars.get(tag) or []
        if rows:
            ax.plot([r[0] for r in rows], [r[1] for r in rows])
        ax.set_title(label)
        ax.set_xlabel("learner version (updates)")
    if scalars.get("loss/entropy"):
        axes[2].axhline(math.log(9), color="grey", linestyle=":", label="uniform (ln 9)")
        axes[2].legend()
    validation = document["validation"]
    ax = axes[3]
    points = [p for p in validation["points"] if p["mean"] is not None]
    ax.plot([p["version"] for p in points], [p["mean"] for p in points], marker="o",
            label="learned")  # fmt: skip
    ax.axhline(validation["compliant"], color="tab:orange", linestyle="--", label="compliant")
    if validation["open_loop"] is not None:
        ax.axhline(validation["open_loop"], color="tab:green", linestyle=":", label="open loop")
    ax.set_title(f"validation: {validation['trials']} fixed arrays, cycles/m")
    ax.set_xlabel("learner version (updates)")
    ax.legend()
    thousands = FuncFormatter(lambda value, _: f"{value / 1000:g}k")
    for ax in axes:
        ax.xaxis.set_major_formatter(thousands)  # 300,000 updates: full numbers overlap
    _save(fig, path)


def online_figure(document: dict[str, Any], rows: list[dict[str, Any]], path: Path) -> None:
    """Set A after online learning, the online updates and the trial database over time."""
    plt = _pyplot()

    entries = [("compliant", document["compliant"], "tab:gray"),
               ("offline", document["offline"], "tab:blue"),
               ("online", document["online"], "tab:green")]  # fmt: skip
    if document["midway"] is not None:
        entries.insert(2, ("online, mid-way", document["midway"], "tab:olive"))
    fig, (ax_bars, ax_updates, ax_db) = plt.subplots(
        1, 3, figsize=(15, 3.8), gridspec_kw={"width_ratios": [3, 1.6, 1.6]}
    )
    n = len(document["compliant"]["trials"])
    width = 0.8 / len(entries)
    x = np.arange(n)
    for k, (label, stats, color) in enumerate(entries):
        values = [math.nan if v is None else float(v) for v in stats["trials"]]
        mean = stats["mean"]
        ax_bars.bar(x + k * width, np.nan_to_num(values), width=width, color=color,
                    label=f"{label} (mean {mean:.2f})" if mean is not None else label)  # fmt: skip
    ax_bars.set_xticks(x + 0.4 - width / 2, [str(i + 1) for i in range(n)])
    ax_bars.set_xlabel("array (evaluation set A, simulation)")
    ax_bars.set_ylabel("cycles per metre (lower is better)")
    ax_bars.legend(fontsize=8)
    t = [r["elapsed_s"] for r in rows]
    ax_updates.plot(t, [r.get("updates") or 0 for r in rows], color="tab:green", label="updates")
    ax_updates.set_xlabel("online training time (s)")
    ax_updates.set_ylabel("learner updates")
    returns = [(r["elapsed_s"], r["mean_episode_return"]) for r in rows
               if r.get("mean_episode_return") is not None]  # fmt: skip
    if returns:
        twin = ax_updates.twinx()
        twin.plot([a for a, _ in returns], [b for _, b in returns], color="tab:red", marker=".")
        twin.set_ylabel("mean episode return", color="tab:red")
    ax_updates.set_title("learner")
    trials = [(r["elapsed_s"], r["replay_trials"]) for r in rows
              if r.get("replay_trials") is not None]  # fmt: skip
    ax_db.step([a for a, _ in trials], [b for _, b in trials], where="post")
    ax_db.axhline(document["database"]["ingested_trials"], color="grey", linestyle=":",
                  label="ingested (hardware + sim)")  # fmt: skip
    ax_db.set_xlabel("online training time (s)")
    ax_db.set_ylabel("trials in replay")
    ax_db.set_title("the recorder grows the database")
    ax_db.legend(fontsize=8)
    fig.suptitle("online learning from the offline policy (body + 6 window workers)")
    _save(fig, path)


def ppo_curves_figure(rows: list[dict[str, Any]], path: Path) -> None:
    """The PPO run's curves from its ``progress.jsonl`` rows: validation (greedy and sampled),
    the critic, the policy's entropy, and the step's size (clipped fraction, KL)."""
    plt = _pyplot()

    def series(column: str) -> tuple[list[int], list[float]]:
        points = [(r["iteration"], r[column]) for r in rows if r.get(column) is not None]
        return [a for a, _ in points], [float(b) for _, b in points]

    panels = [
        ("validation (10 development arrays)", "cycles/m (lower is better)",
         [("validation_mean", "greedy"), ("validation_sampled_mean", "sampled")]),
        ("critic", "value loss", [("value_loss", "value loss")]),
        ("critic", "explained variance", [("explained_variance", "explained variance")]),
        ("policy", "entropy (nats)", [("entropy", "entropy")]),
        ("step", "fraction", [("clipped", "ratio clipped"), ("grad_clipped", "grad norm clipped")]),
        ("step", "KL to the rollout policy", [("kl", "approx. KL")]),
    ]  # fmt: skip
    fig, axes = plt.subplots(2, 3, figsize=(14, 6.5))
    for ax, (title, ylabel, columns) in zip(axes.flat, panels, strict=True):
        for column, label in columns:
            x, y = series(column)
            ax.plot(x, y, marker="." if len(x) < 40 else None, label=label)
        ax.set_title(title)
        ax.set_xlabel("iteration")
        ax.set_ylabel(ylabel)
        if len(columns) > 1:
            ax.legend(fontsize=8)
    fig.suptitle("online PPO for the six windows")
    _save(fig, path)


def ablations_figure(document: dict[str, Any], path: Path) -> None:
    """Each ablation's learned policy on set A beside the compliant controller."""
    plt = _pyplot()

    names = ["compliant", *document["variants"]]
    entries = [document["compliant"], *(v["learned"] for v in document["variants"].values())]
    means = [e["mean"] for e in entries]
    stds = [float(np.sqrt(e["variance"])) for e in entries]
    fig, ax = plt.subplots(figsize=(7, 3.4))
    ax.bar(range(len(names)), means, yerr=stds, capsize=4,
           color=["tab:gray"] + ["tab:blue"] * (len(names) - 1))  # fmt: skip
    ax.set_xticks(range(len(names)), names, rotation=15)
    ax.set_ylabel("cycles per metre (lower is better)")
    ax.set_title(
        f"ablations on evaluation set A, {document['episodes_per_worker']} episodes per worker"
    )
    _save(fig, path)
