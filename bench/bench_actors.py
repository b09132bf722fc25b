"""Actors and sessions: what the bus costs an A3C worker, and how the session scales.

1. env steps/s of an ``env`` actor (CartPole-v1, then seasnake/SnakeWindows-v0) pushing every
   gradient to a real learner and streaming every transition to a real replay server, against
   the same environment loop (same policy, same rollouts, same gradient computation) without
   any networking.
2. control steps/s of a window session (``body`` + 6 ``window`` processes + learner) against
   the in-process environment loop (one process choosing the 6 windows' actions itself).
3. aggregate env steps/s with 1, 2 and 4 CartPole actor processes.

The learner runs with a negligible learning rate so the policy (and so the episode lengths)
stay the same across every measurement. Everything runs on its own router on a free port, in a
process of its own as in a deployment (a router inside the benchmark's process would put its
routing of every frame into the env actor's CPU figure).

    .venv/bin/python bench/bench_actors.py [--seconds 15] [--cartpole-only]
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]

from seasnake.common.bus import free_port, open_session, start_router, wait_for_json  # noqa: E402
from seasnake.common.bus_settings import BusSettings  # noqa: E402
from seasnake.common.codec import decode  # noqa: E402
from seasnake.common.envs import make_env  # noqa: E402
from seasnake.common.keys import Keys  # noqa: E402
from seasnake.common.messages.body import BodyStep  # noqa: E402
from seasnake.common.messages.learner import GradientPacket  # noqa: E402
from seasnake.common.numpy_policy import NumpyActor  # noqa: E402
from seasnake.services.actors.a3c import RolloutBuilder, compute_gradient  # noqa: E402
from seasnake.services.actors.env_actor import run_env_actor  # noqa: E402
from seasnake.services.actors.runtime import ActorContext  # noqa: E402
from seasnake.services.actors.settings import A3CSettings  # noqa: E402
from seasnake.services.learner.client import LearnerClient  # noqa: E402

FROZEN_LR = "1e-12"


def spawn(args: list[str], env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, *args], cwd=REPO, env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip


ROUTER_MAIN = (
    "import signal, sys\n"
    "from seasnake.common.bus import start_router\n"
    "signal.signal(signal.SIGTERM, lambda *_: None)\n"
    "router = start_router([sys.argv[1]])\n"
    "signal.pause()\n"
    "router.close()\n"
)


def spawn_router(endpoint: str) -> subprocess.Popen:
    """A Zenoh router process on ``endpoint``, once it accepts connections."""
    proc = spawn(["-c", ROUTER_MAIN, endpoint], dict(os.environ))
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and proc.poll() is None:
        with socket.socket() as sock:
            if sock.connect_ex((host, int(port))) == 0:
                return proc
        time.sleep(0.05)
    halt([proc])
    raise RuntimeError(f"the router on {endpoint} did not start")


def halt(procs: list[subprocess.Popen]) -> None:
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
    for proc in procs:
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def local_loop(
    model: torch.nn.Module, env_id: str, steps: int, settings: A3CSettings
) -> tuple[float, float]:
    """The env actor's loop without networking; env steps per second (wall, CPU)."""
    env = make_env(env_id)
    obs, _ = env.reset(seed=0)
    rollout = RolloutBuilder()
    policy = NumpyActor(model, np.random.default_rng(0))  # as A3CActor acts (discrete envs)
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        action = policy.act(obs) if model.spec.rows else policy.act(obs).reshape(())
        next_obs, reward, terminated, truncated, _ = env.step(action)
        rollout.append(obs, action, float(reward), terminated)
        obs = next_obs
        if terminated or truncated or len(rollout) >= settings.n_steps:
            batch = rollout.drain(obs, terminated)
            compute_gradient(
                model, batch.obs, batch.actions, batch.returns(model, settings.gamma), settings
            )
            if terminated or truncated:
                obs, _ = env.reset()
    rate = steps / (time.perf_counter() - start), steps / (time.process_time() - cpu)
    env.close()
    return rate


def bench_env_actor(
    bus: BusSettings, steps: int, rounds: int, env_id: str = "CartPole-v1"
) -> dict[str, float]:
    keys = Keys(bus.namespace)
    session = open_session(bus)
    stop = threading.Event()
    ctx = ActorContext(session=session, keys=keys, actor_id="bench-env", kind="env", stop=stop)
    settings = A3CSettings()
    local, networked, local_cpu, networked_cpu = [], [], [], []
    try:
        learner = LearnerClient(session, keys, "bench-env", "env", lambda _spec: None, stop=stop)
        assert learner.wait_ready()
        model = learner.model
        learner.close()
        for _ in range(rounds):
            wall, cpu = local_loop(model, env_id, steps, settings)
            local.append(wall)
            local_cpu.append(cpu)
            start, cpu_start = time.perf_counter(), time.process_time()
            counters = run_env_actor(ctx, env_id, seed=0, settings=settings, max_steps=steps)
            networked.append(counters["env_steps"] / (time.perf_counter() - start))
            networked_cpu.append(counters["env_steps"] / (time.process_time() - cpu_start))
            assert counters["pushed"] == counters["gradients"], counters
            assert counters["transitions"] == counters["env_steps"], counters
    finally:
        session.close()
    # best of the rounds: on a shared machine the least-disturbed round is the closest to the
    # code's own cost; the rounds alternate so both sides see the same background
    return {
        "local": max(local),
        "networked": max(networked),
        "ratio": max(networked) / max(local),
        "local_cpu": max(local_cpu),
        "networked_cpu": max(networked_cpu),
        "ratio_cpu": max(networked_cpu) / max(local_cpu),
        "ratio_median": statistics.median(n / b for n, b in zip(networked, local, strict=True)),
        "ratio_cpu_median": statistics.median(
            n / b for n, b in zip(networked_cpu, local_cpu, strict=True)
        ),
    }


def count_over(session, key: str, frame_type, seconds: float, field: str | None) -> float:
    """Messages (or the sum of a header field) per second on ``key`` over ``seconds``."""
    total = [0.0]

    def on(sample) -> None:
        try:
            header, _ = decode(sample.payload.to_bytes(), frame_type)
        except ValueError:
            return
        total[0] += getattr(header, field) if field else 1

    sub = session.declare_subscriber(key, on)
    time.sleep(seconds)
    sub.undeclare()
    return total[0] / seconds


def bench_windows(bus: BusSettings, env: dict[str, str], seconds: float) -> dict[str, float]:
    from seasnake.common.model import ActorCritic, window_policy_spec

    model = ActorCritic(window_policy_spec())
    snake = gym.make("seasnake/SnakeWindows-v0", seed=0)
    obs, _ = snake.reset(seed=0)
    start, steps = time.perf_counter(), 0
    while time.perf_counter() - start < seconds:
        obs, _, terminated, truncated, _ = snake.step(model.act(obs))
        steps += 1
        if terminated or truncated:
            obs, _ = snake.reset()
    local = steps / (time.perf_counter() - start)
    snake.close()
    procs = [spawn(["-m", "seasnake.services.actors", "body", "--seed", "0"], env)]
    procs += [
        spawn(["-m", "seasnake.services.actors", "window", "--window", str(j)], env)
        for j in range(6)
    ]
    session = open_session(bus)
    keys = Keys(bus.namespace)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            status = wait_for_json(session, keys.learner_status, 10)
            if status.get("actors_alive", 0) >= 7 and status["version"] >= 6:
                break  # the body and its 6 windows are up and learning
            time.sleep(0.5)
        session_rate = count_over(session, keys.body_step("body-0"), BodyStep, seconds, None)
    finally:
        halt(procs)
        session.close()
    return {"local": local, "session": session_rate, "ratio": session_rate / local}


def bench_scaling(bus: BusSettings, env: dict[str, str], seconds: float) -> dict[int, float]:
    rates = {}
    keys = Keys(bus.namespace)
    for count in (1, 2, 4):
        procs = [
            spawn(
                ["-m", "seasnake.services.actors", "env", "--env", "CartPole-v1", "--seed", str(i)],
                env,
            )
            for i in range(count)
        ]
        session = open_session(bus)
        try:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                status = wait_for_json(session, keys.learner_status, 10)
                if status.get("actors_alive", 0) >= count and status["updates"] > 20 * count:
                    break
                time.sleep(0.5)
            time.sleep(2.0)  # let every actor reach its stride
            rates[count] = count_over(
                session, keys.learner_gradients, GradientPacket, seconds, "env_steps"
            )
        finally:
            halt(procs)
            session.close()
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per round")
    parser.add_argument("--snake-steps", type=int, default=500, help="snake env steps per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument(
        "--cartpole-only", action="store_true", help="only the CartPole env actor comparison"
    )
    parser.add_argument(
        "--embedded-router",
        action="store_true",
        help="run the router inside this process (how the figures before 13 Dec 12:30 were made)",
    )
    args = parser.parse_args()
    # `timeout` / SIGTERM: unwind through the finally below, so no service process is left behind
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    torch.set_num_threads(1)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    embedded = start_router([endpoint]) if args.embedded_router else None
    router = spawn(["-c", "pass"], dict(os.environ)) if embedded else spawn_router(endpoint)
    bus = BusSettings(zenoh_connect=[endpoint], namespace=f"bench{os.getpid()}")
    env = {**os.environ, "SEASNAKE_ZENOH_CONNECT": endpoint, "SEASNAKE_NAMESPACE": bus.namespace}
    load = os.getloadavg()[0]
    replay_dir = Path(f"/tmp/seasnake-bench-actors-{os.getpid()}")
    replay = spawn(["-m", "seasnake.cli.app", "replay", "--data-dir", str(replay_dir)], env)
    learner = spawn(
        ["-m", "seasnake.cli.app", "learner", "--env", "CartPole-v1", "--lr", FROZEN_LR], env
    )
    try:
        session = open_session(bus)
        wait_for_json(session, Keys(bus.namespace).learner_status, 180)
        wait_for_json(session, Keys(bus.namespace).replay_status, 180)
        session.close()
        env_result = bench_env_actor(bus, args.steps, args.rounds)
        if args.cartpole_only:
            r = env_result
            print(f"load average at start: {load:.1f}")
            print(
                f"CartPole-v1 env actor: {r['networked']:,.0f} env steps/s against "
                f"{r['local']:,.0f} without the bus ({r['ratio']:.2f}); per CPU second "
                f"{r['networked_cpu']:,.0f} against {r['local_cpu']:,.0f} ({r['ratio_cpu']:.2f}); "
                f"medians of the paired rounds' ratios {r['ratio_median']:.2f} (wall), "
                f"{r['ratio_cpu_median']:.2f} (CPU)"
            )
            print(f"raw: env {env_result}")
            return
        scaling = bench_scaling(bus, env, args.seconds)
        halt([learner])
        learner = spawn(
            ["-m", "seasnake.cli.app", "learner", "--lr", FROZEN_LR], env
        )  # window policy
        session = open_session(bus)
        wait_for_json(session, Keys(bus.namespace).learner_status, 180)
        session.close()
        snake = bench_env_actor(bus, args.snake_steps, args.rounds, "seasnake/SnakeWindows-v0")
        windows = bench_windows(bus, env, args.seconds)
    finally:
        halt([learner, replay, router])
        if embedded is not None:
            embedded.close()
        subprocess.run(["rm", "-rf", str(replay_dir)], check=False)
    print(f"load average at start: {load:.1f}")
    print("| measure | seasnake | baseline | ratio |")
    print("|---|---|---|---|")
    print(
        f"| env actor, CartPole-v1 env steps/s (gradients + transitions streamed) | "
        f"{env_result['networked']:,.0f} | {env_result['local']:,.0f} (same loop, no bus) | "
        f"{env_result['ratio']:.2f} |"
    )
    print(
        f"| same, env steps per CPU second of the actor process (all its threads) | "
        f"{env_result['networked_cpu']:,.0f} | {env_result['local_cpu']:,.0f} | "
        f"{env_result['ratio_cpu']:.2f} |"
    )
    print(
        f"| env actor, seasnake/SnakeWindows-v0 env steps/s (same streaming) | "
        f"{snake['networked']:,.1f} | {snake['local']:,.1f} (same loop, no bus) | "
        f"{snake['ratio']:.2f} |"
    )
    print(
        f"| same, env steps per CPU second of the actor process | "
        f"{snake['networked_cpu']:,.1f} | {snake['local_cpu']:,.1f} | {snake['ratio_cpu']:.2f} |"
    )
    print(
        f"| window session control steps/s (body + 6 window processes) | "
        f"{windows['session']:,.1f} | {windows['local']:,.1f} (in-process env loop) | "
        f"{windows['ratio']:.2f} |"
    )
    base = scaling[1]
    for count, rate in scaling.items():
        print(
            f"| {count} CartPole actor process(es), aggregate env steps/s | {rate:,.0f} | "
            f"{base:,.0f} (1 actor) | {rate / base:.2f} |"
        )
    print(f"raw: env {env_result}, snake {snake}, windows {windows}, scaling {scaling}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
