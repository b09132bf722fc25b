"""``report.md``: the paper experiment's numbers as Markdown tables, straight from its JSON (so a
results page quotes what the run wrote, not a retyped copy)."""

from __future__ import annotations

from typing import Any

from seasnake.common.comparison import describe


def _f(value: Any, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _row(label: str, stats: dict[str, Any] | None) -> str:
    if not stats:
        return f"| {label} | (not run) | | |"
    trials = " ".join(_f(v) for v in stats["trials"])
    return f"| {label} | {trials} | {_f(stats['mean'])} | {_f(stats['variance'])} |"


def markdown(results: dict[str, Any]) -> str:
    lines: list[str] = []
    add = lines.append
    stages = results["stages"]
    add("| stage | wall-clock (s) | runs |")
    add("|---|---|---|")
    for name, entry in stages.items():
        add(f"| {name} | {entry['seconds']:.0f} | {entry['runs']} |")
    add("")
    sim = results["sim_db"]
    add(
        f"Simulated database: {sim['trials']} of {sim['trials_planned']} planned trials of "
        f"{sim['seconds']:.0f} s ({sim['steps']} steps), seed {sim['seed']}"
        + (f", time-boxed at {sim['time_box_s']:.0f} s" if sim.get("time_boxed") else "")
        + (f", generation {sim['generation_s']:.0f} s" if sim.get("generation_s") else "")
        + "."
    )
    add("")
    hardware = results["hardware"]
    add("Robot logs (shipped database), cycles per metre:")
    add("")
    add("| controller | per trial | mean | variance |")
    add("|---|---|---|---|")
    add(_row("compliant (robot)", hardware.get("compliant")))
    add(_row("learned (robot)", hardware.get("learned")))
    add("")
    calibration = results["calibration"]
    add("Calibration (before training), cycles per metre:")
    add("")
    add("| set | controller | per trial | mean | variance |")
    add("|---|---|---|---|---|")
    for name, entry in calibration["sets"].items():
        for label, key in (("compliant", "compliant"), ("open loop", "open_loop")):
            row = _row(label, entry.get(key))
            add(f"| {name} (seed {entry['seed']}) " + row)
    torque = calibration.get("hardware_compliant", {}).get("lateral_torque") or {}
    sim_torque = calibration.get("sim_compliant_lateral_torque") or {}
    add("")
    add(
        "Lateral |tau_ext| p50 / p90 / p99 (N m), compliant: robot "
        f"{_f(torque.get('p50'))} / {_f(torque.get('p90'))} / {_f(torque.get('p99'))}, "
        f"simulation (set A) {_f(sim_torque.get('p50'))} / {_f(sim_torque.get('p90'))} / "
        f"{_f(sim_torque.get('p99'))}."
    )
    add("")
    training = results["training"]
    workers = training.get("episodes_by_worker") or {}
    add(
        f"Training: {training.get('updates')} updates in {training.get('train_s', 0):.0f} s "
        f"(stop: {training.get('stop_reason')}); episodes per worker "
        + ", ".join(f"{k} {v}" for k, v in sorted(workers.items()))
        + f" (target {training.get('episodes_target')}); rejected gradients "
        f"{(training.get('gradients') or {}).get('rejected')}; final losses "
        f"{training.get('losses')}."
    )
    add("")
    validation = results["validation"]
    add(
        f"Validation ({validation['trials']} fixed arrays, seed {validation['seed']}; compliant "
        f"{_f(validation['compliant'])}, open loop {_f(validation['open_loop'])}):"
    )
    add("")
    add("| version | per trial | mean |")
    add("|---|---|---|")
    for point in validation["points"]:
        trials = " ".join(_f(v) for v in point["trials"])
        add(f"| {point['version']} | {trials} | {_f(point['mean'])} |")
    add("")
    evaluation = results["evaluation"]
    for name, entry in evaluation["sets"].items():
        v = entry["verdict"]
        add(f"Evaluation {name} (seed {entry['seed']}, {len(entry['learned']['trials'])} arrays):")
        add("")
        add("| controller | per trial | mean | variance |")
        add("|---|---|---|---|")
        add(_row("learned (greedy)", entry["learned"]))
        if entry.get("learned_sampled"):
            add(_row("learned (sampled)", entry["learned_sampled"]))
        add(_row("compliant", entry["compliant"]))
        if entry.get("open_loop"):
            add(_row("open loop", entry["open_loop"]))
        add("")
        add(f"- {describe('greedy', v, 'compliant')}; smaller variance: {v['smaller_variance']};"
            f" target met: {v['target']}.")  # fmt: skip
        if entry.get("verdict_sampled"):
            add(f"- {describe('sampled', entry['verdict_sampled'], 'compliant')}.")
        if entry.get("vs_open_loop"):
            add(f"- {describe('greedy', entry['vs_open_loop'], 'open loop')}.")
        add("")
    add(f"Target reached on both sets: {evaluation['target_reached']}.")
    return "\n".join(lines) + "\n"
