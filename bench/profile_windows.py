"""Where a window session's control step goes: CPU per step of every process, and py-spy.

Starts the window session as ``bench/bench_actors.py`` does (router, replay, a learner with a
frozen learning rate, ``body`` + 6 ``window`` processes), waits until it steps, then over
``--seconds``: control steps/s (the body's ``BodyStep`` frames), each process's CPU
milliseconds per control step (``/proc/PID/stat``), the machine's busy cores, and (with
``--py-spy``) a py-spy profile of the body and of window 0, folded into the functions that took
the most samples (py-spy is not a project dependency: ``.venv/bin/pip install py-spy``). Also
the in-process loop's step split (physics vs. the policy). ``--before-code DIR`` alternates
sessions whose body and windows run another commit's code (``DIR/seasnake/{common,services,cli,
deploy}`` from ``git archive``) with this tree's.

    .venv/bin/python bench/profile_windows.py [--seconds 15] [--py-spy]
"""

from __future__ import annotations

import argparse
import collections
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from bench_actors import FROZEN_LR, free_port, halt, spawn, spawn_router  # noqa: E402
from bench_scaling import cpu_seconds, machine_busy_seconds  # noqa: E402

from seasnake.common.bus import open_session, wait_for_json  # noqa: E402
from seasnake.common.bus_settings import BusSettings  # noqa: E402
from seasnake.common.keys import Keys  # noqa: E402


def in_process_split(seconds: float) -> dict[str, float]:
    """The in-process loop's ms per step: physics (env.step) and the policy (model.act)."""
    from seasnake.common.model import ActorCritic, window_policy_spec

    model = ActorCritic(window_policy_spec())
    env = gym.make("seasnake/SnakeWindows-v0", seed=0)
    obs, _ = env.reset(seed=0)
    act = step = 0.0
    steps = 0
    start, cpu = time.perf_counter(), time.process_time()
    while time.perf_counter() - start < seconds:
        t0 = time.perf_counter()
        action = model.act(obs)
        t1 = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        t2 = time.perf_counter()
        act, step, steps = act + t1 - t0, step + t2 - t1, steps + 1
        if terminated or truncated:
            obs, _ = env.reset()
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    env.close()
    return {
        "steps_per_s": steps / wall,
        "act_ms": act / steps * 1e3,
        "env_ms": step / steps * 1e3,
        "cpu_ms": cpu / steps * 1e3,
    }


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds of each of a process's threads, summed by thread name (``comm``: the
    Python main thread, zenoh's runtime threads, torch's...)."""
    ticks = os.sysconf("SC_CLK_TCK")
    out: collections.Counter[str] = collections.Counter()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            name = (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[name] += (int(fields[11]) + int(fields[12])) / ticks
    return dict(out)


def fold(raw: Path, top: int = 12) -> list[tuple[str, float]]:
    """py-spy's raw (collapsed) stacks -> the share of samples in which each function appears
    (inclusive), the most frequent first."""
    inclusive: collections.Counter[str] = collections.Counter()
    total = 0
    for line in raw.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        n = int(count)
        total += n
        seen = set()
        for frame in stack.split(";"):
            name = frame.split(" (")[0] + " " + frame.rsplit("/", 1)[-1].split(":")[0].rstrip(")")
            if name not in seen:
                seen.add(name)
                inclusive[name] += n
    return [(name, n / max(total, 1)) for name, n in inclusive.most_common(top)]


def profile_session(args: argparse.Namespace, code: Path | None, tag: str) -> dict:
    """One window session (body and windows from ``code`` if given: an export of another
    commit, put first on their PYTHONPATH), measured over ``args.seconds``."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = spawn_router(endpoint)
    bus = BusSettings(zenoh_connect=[endpoint], namespace=f"prof{os.getpid()}{tag}")
    env = {**os.environ, "SEASNAKE_ZENOH_CONNECT": endpoint, "SEASNAKE_NAMESPACE": bus.namespace}
    actor_env = {**env, "PYTHONPATH": str(code)} if code else env
    replay_dir = args.out / f"replay-{tag}"
    replay = spawn(["-m", "seasnake.cli.app", "replay", "--data-dir", str(replay_dir)], env)
    learner = spawn(["-m", "seasnake.cli.app", "learner", "--lr", FROZEN_LR], env)
    procs: dict[str, subprocess.Popen] = {"router": router, "replay": replay, "learner": learner}
    session = open_session(bus)
    keys = Keys(bus.namespace)
    spies = []
    try:
        wait_for_json(session, keys.learner_status, 180)
        wait_for_json(session, keys.replay_status, 180)
        procs["body"] = spawn(["-m", "seasnake.services.actors", "body", "--seed", "0"], actor_env)
        for j in range(6):
            procs[f"window-{j}"] = spawn(
                ["-m", "seasnake.services.actors", "window", "--window", str(j)], actor_env
            )
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            status = wait_for_json(session, keys.learner_status, 10)
            if status.get("actors_alive", 0) >= 7 and status["version"] >= 6:
                break
            time.sleep(0.5)
        time.sleep(2.0)
        if args.py_spy:
            spy = shutil.which("py-spy") or str(Path(sys.executable).parent / "py-spy")
            for name in ("body", "window-0"):
                out = args.out / f"{name}-{tag}.txt"
                cmd = [spy, "record", "--format", "raw", "--rate", "250", "--duration",
                       str(int(args.seconds)), "--pid", str(procs[name].pid), "-o", str(out),
                       "--nonblocking"]  # fmt: skip
                spy_proc = subprocess.Popen(
                    cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
                )
                spies.append((name, out, spy_proc))
        arrivals = [0]
        sub = session.declare_subscriber(
            keys.body_step("body-0"), lambda _s: arrivals.__setitem__(0, arrivals[0] + 1)
        )
        before = {name: cpu_seconds(p.pid) for name, p in procs.items()}
        threads_before = {n: thread_cpu(procs[n].pid) for n in ("body", "window-0")}
        busy = machine_busy_seconds()
        start = time.perf_counter()
        time.sleep(args.seconds)
        wall = time.perf_counter() - start
        steps = arrivals[0]
        after = {name: cpu_seconds(p.pid) for name, p in procs.items()}
        threads_after = {n: thread_cpu(procs[n].pid) for n in ("body", "window-0")}
        machine = (machine_busy_seconds() - busy) / wall
        sub.undeclare()
        for _, _, proc in spies:
            proc.wait(timeout=args.seconds + 60)
    finally:
        session.close()
        halt(list(procs.values())[::-1])
        shutil.rmtree(replay_dir, ignore_errors=True)
    per_step = {name: (after[name] - before[name]) / max(steps, 1) * 1e3 for name in procs}
    threads = {
        name: {
            thread: (cpu - threads_before[name].get(thread, 0.0)) / max(steps, 1) * 1e3
            for thread, cpu in threads_after[name].items()
        }
        for name in ("body", "window-0")
    }
    return {"tag": tag, "rate": steps / wall, "wall": wall, "machine": machine,
            "cpu_ms_per_step": per_step, "threads": threads, "spies": spies}  # fmt: skip


def report(result: dict, local_rate: float) -> None:
    rate = result["rate"]
    print(f"session [{result['tag']}]: {rate:.1f} control steps/s "
          f"({1000 / max(rate, 1e-9):.2f} ms per step), / in-process {rate / local_rate:.2f}; "
          f"machine busy {result['machine']:.2f} of 2 cores")  # fmt: skip
    print("| process | CPU ms per control step | cores used |")
    print("|---|---|---|")
    total = 0.0
    for name, ms in result["cpu_ms_per_step"].items():
        total += ms
        print(f"| {name} | {ms:.2f} | {ms * rate / 1000:.2f} |")
    print(f"| all session processes | {total:.2f} | {total * rate / 1000:.2f} |")
    for name, spent in result["threads"].items():
        shown = ", ".join(f"{t} {ms:.2f}" for t, ms in sorted(spent.items(), key=lambda x: -x[1])
                          if ms >= 0.01)  # fmt: skip
        print(f"{name} threads, CPU ms per control step: {shown}")
    for name, out, _ in result["spies"]:
        if out.is_file():
            print(f"py-spy {name} (share of samples, inclusive):")
            for function, share in fold(out):
                print(f"  {share:6.1%}  {function}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--py-spy", action="store_true", help="also profile body and window 0")
    parser.add_argument("--out", type=Path, default=Path("/tmp/seasnake-profile-windows"))
    parser.add_argument(
        "--before-code", type=Path, default=None,
        help="also run body and windows from this tree (a folder holding seasnake/{common,"
        "services,cli,deploy} of another commit), alternating with this one",
    )  # fmt: skip
    parser.add_argument("--rounds", type=int, default=1, help="alternations with --before-code")
    args = parser.parse_args()
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0]
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    split = in_process_split(min(args.seconds, 10.0))
    results = []
    for k in range(args.rounds if args.before_code else 1):
        if args.before_code:
            results.append(profile_session(args, args.before_code, f"before{k}"))
        results.append(profile_session(args, None, f"after{k}" if args.before_code else "now"))
    print(f"started {started}; load average at start {load:.2f}, end {os.getloadavg()[0]:.2f}")
    print(
        f"in-process loop: {split['steps_per_s']:.1f} steps/s, physics {split['env_ms']:.2f} ms "
        f"+ policy {split['act_ms']:.2f} ms per step (wall); {split['cpu_ms']:.2f} CPU ms per step"
    )
    for result in results:
        report(result, split["steps_per_s"])


if __name__ == "__main__":
    main()
