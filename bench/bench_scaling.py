"""Scaling and distance: how the session grows with actors, and what network latency does to it.

1. ``scaling``: aggregate env steps/s and learner updates/s with 1, 2, 4 and 8 CartPole ``env``
   actor processes (one router, learner, replay), with each role's CPU share over the window
   (from ``/proc/PID/stat``), so the table says where the bottleneck moves.
2. ``distance``: actors "on other hosts": in their own network namespace joined to this one by
   a veth pair, every byte between them and the main router held D ms each way (round trip 2D)
   by ``bench/delay_proxy.py`` in the far namespace (``tc netem`` is what the issue asked for;
   this kernel has no ``sch_netem``), for D in 0, 1 and 10 ms. Measured: the window session
   (body, learner, replay here; the 6 ``window`` processes behind the link) in control steps/s
   with the gaps between steps, and 2 CartPole env actors behind the link in env steps/s, both
   with the learner's staleness (version lag, own lag, stale rejections) and publish->applied
   latency. ``--topology direct``: the far actors connect to the main router across the link;
   ``per-side``: a router in the namespace joined to the main one across the link, the far
   actors its clients (deploy/multi-host.md's layout).

Namespaces and links are named ``ps*`` and removed at the end (also on SIGTERM); needs root.

    .venv/bin/python bench/bench_scaling.py scaling [--seconds 15]
    .venv/bin/python bench/bench_scaling.py distance [--seconds 20] [--topology direct|per-side]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from bench_actors import FROZEN_LR, count_over, free_port, halt  # noqa: E402

from seasnake.common.bus import open_session, wait_for_json  # noqa: E402
from seasnake.common.bus_settings import BusSettings  # noqa: E402
from seasnake.common.keys import Keys  # noqa: E402
from seasnake.common.messages.learner import GradientPacket  # noqa: E402

NETNS = "ps-far"
VETH_HOST, VETH_FAR = "ps-veth0", "ps-veth1"
HOST_IP, FAR_IP = "10.231.7.1", "10.231.7.2"
TICKS = os.sysconf("SC_CLK_TCK")

ROUTER_MAIN = (
    "import signal, sys, threading\n"
    "from seasnake.cli.router import router_config\n"
    "import zenoh\n"
    "stop = threading.Event()\n"
    "signal.signal(signal.SIGTERM, lambda *_: stop.set())\n"
    "listen = sys.argv[1].split(',')\n"
    "connect = [e for e in sys.argv[2:3] if e]\n"
    "session = zenoh.open(router_config(listen, connect))\n"
    "stop.wait()\n"
    "session.close()\n"
)


def spawn(args: list[str], env: dict[str, str], netns: str | None = None) -> subprocess.Popen:
    """A Python process (in ``netns`` if given: ``ip netns exec`` execs it, same pid)."""
    prefix = ["ip", "netns", "exec", netns] if netns else []
    return subprocess.Popen(
        [*prefix, sys.executable, *args], cwd=REPO, env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip


def spawn_router(listen: list[str], connect: str = "", netns: str | None = None):
    """A router process, once its first endpoint accepts connections (probed from inside
    ``netns`` for a router there)."""
    proc = spawn(["-c", ROUTER_MAIN, ",".join(listen), connect], dict(os.environ), netns)
    host, port = listen[0].removeprefix("tcp/").rsplit(":", 1)
    probe = f"import socket; socket.create_connection(({host!r}, {port}), timeout=1).close()"
    prefix = ["ip", "netns", "exec", netns] if netns else []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"router on {listen} exited ({proc.returncode})")
        check = [*prefix, sys.executable, "-c", probe]
        if subprocess.run(check, capture_output=True, check=False).returncode == 0:
            return proc
        time.sleep(0.2)
    halt([proc])
    raise RuntimeError(f"router on {listen} did not listen")


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (its threads included)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / TICKS


def machine_busy_seconds() -> float:
    """CPU seconds the whole machine spent busy (every core, from /proc/stat)."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    idle = fields[3] + fields[4]
    return (sum(fields[:8]) - idle) / TICKS


def cpu_shares(roles: dict[str, list[subprocess.Popen]], seconds_fn) -> tuple[dict, object]:
    """Run ``seconds_fn()`` and return each role's CPU (cores used) over it, and its result;
    ``machine`` is every process on the machine (the other engineers' work included)."""
    before = {role: sum(cpu_seconds(p.pid) for p in procs) for role, procs in roles.items()}
    busy = machine_busy_seconds()
    start = time.perf_counter()
    result = seconds_fn()
    wall = time.perf_counter() - start
    after = {role: sum(cpu_seconds(p.pid) for p in procs) for role, procs in roles.items()}
    shares = {role: (after[role] - before[role]) / wall for role in roles}
    shares["machine"] = (machine_busy_seconds() - busy) / wall
    return shares, result


def learner_window(session, keys: Keys, seconds: float, measure) -> dict:
    """``measure()`` between two learner status reads: updates/s and staleness over it."""
    first = wait_for_json(session, keys.learner_status, 10)
    start = time.monotonic()
    value = measure()
    last = wait_for_json(session, keys.learner_status, 10)
    wall = time.monotonic() - start
    rejected = last["gradients"]["rejected"]
    return {
        "value": value,
        "updates_per_s": (last["updates"] - first["updates"]) / wall,
        "lag_p50": last["staleness"]["p50"],
        "lag_p99": last["staleness"]["p99"],
        "own_lag_p99": last["staleness"]["own_lag"]["p99"],
        "stale": rejected.get("stale", 0) - first["gradients"]["rejected"].get("stale", 0),
        "latency_p50_ms": last["latency_ms"]["p50"],
        "latency_p99_ms": last["latency_ms"]["p99"],
    }


def wait_actors(session, keys: Keys, count: int, min_updates: int) -> None:
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        status = wait_for_json(session, keys.learner_status, 10)
        if status.get("actors_alive", 0) >= count and status["updates"] >= min_updates:
            return
        time.sleep(0.5)
    raise TimeoutError(f"{count} actors did not come up")


class Services:
    """Router, replay and learner on this host (the learner on ``env_id``)."""

    def __init__(self, env_id: str | None, listen_extra: list[str] | None = None) -> None:
        port = free_port()
        self.local = f"tcp/127.0.0.1:{port}"
        listen = [self.local] + [f"tcp/{ip}:{port}" for ip in (listen_extra or [])]
        self.port = port
        self.router = spawn_router(listen)
        self.namespace = f"scale{os.getpid()}"
        self.env = {**os.environ, "SEASNAKE_ZENOH_CONNECT": self.local,
                    "SEASNAKE_NAMESPACE": self.namespace}  # fmt: skip
        self.bus = BusSettings(zenoh_connect=[self.local], namespace=self.namespace)
        self.keys = Keys(self.namespace)
        self.replay_dir = Path(f"/tmp/seasnake-bench-scaling-{os.getpid()}")
        self.replay = spawn(
            ["-m", "seasnake.cli.app", "replay", "--data-dir", str(self.replay_dir)], self.env
        )
        learner_args = ["-m", "seasnake.cli.app", "learner", "--lr", FROZEN_LR]
        if env_id:
            learner_args += ["--env", env_id]
        self.learner = spawn(learner_args, self.env)
        self.session = open_session(self.bus)
        wait_for_json(self.session, self.keys.learner_status, 180)
        wait_for_json(self.session, self.keys.replay_status, 180)

    def close(self) -> None:
        self.session.close()
        halt([self.learner, self.replay, self.router])
        subprocess.run(["rm", "-rf", str(self.replay_dir)], check=False)


def env_actor_args(seed: int) -> list[str]:
    return ["-m", "seasnake.services.actors", "env", "--env", "CartPole-v1", "--seed", str(seed)]


def bench_scaling(seconds: float, counts: list[int]) -> list[dict]:
    services = Services("CartPole-v1")
    rows = []
    try:
        for count in counts:
            actors = [spawn(env_actor_args(i), services.env) for i in range(count)]
            try:
                wait_actors(services.session, services.keys, count, 20 * count)
                time.sleep(2.0)
                roles = {"learner": [services.learner], "router": [services.router],
                         "replay": [services.replay], "actors": actors}  # fmt: skip
                shares, window = cpu_shares(
                    roles,
                    lambda: learner_window(
                        services.session, services.keys, seconds,
                        lambda: count_over(services.session, services.keys.learner_gradients,
                                           GradientPacket, seconds, "env_steps"),
                    ),
                )  # fmt: skip
                rows.append({"actors": count, **window, "cpu": shares})
                print(rows[-1], flush=True)
            finally:
                halt(actors)
    finally:
        services.close()
    return rows


# --- distance ---------------------------------------------------------------------------------


def sh(*args: str, check: bool = True) -> None:
    subprocess.run(list(args), check=check, capture_output=True)


def make_link() -> None:
    remove_link()
    sh("ip", "netns", "add", NETNS)
    sh("ip", "link", "add", VETH_HOST, "type", "veth", "peer", "name", VETH_FAR)
    sh("ip", "link", "set", VETH_FAR, "netns", NETNS)
    sh("ip", "addr", "add", f"{HOST_IP}/24", "dev", VETH_HOST)
    sh("ip", "link", "set", VETH_HOST, "up")
    sh("ip", "netns", "exec", NETNS, "ip", "addr", "add", f"{FAR_IP}/24", "dev", VETH_FAR)
    sh("ip", "netns", "exec", NETNS, "ip", "link", "set", VETH_FAR, "up")
    sh("ip", "netns", "exec", NETNS, "ip", "link", "set", "lo", "up")


def spawn_delay(delay_ms: float, target_port: int) -> tuple[subprocess.Popen, int]:
    """The delaying relay in the far namespace (``bench/delay_proxy.py``: this kernel has no
    ``sch_netem``), towards the main router across the veth link; its local port there."""
    port = free_port()  # free on the host; the namespace has its own, empty, port space
    relay = REPO / "bench" / "delay_proxy.py"
    proc = spawn([str(relay), str(port), HOST_IP, str(target_port), str(delay_ms)],
                 dict(os.environ), NETNS)  # fmt: skip
    deadline = time.monotonic() + 20
    probe = f"import socket; socket.create_connection(('127.0.0.1', {port}), timeout=1).close()"
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError("the delay relay exited")
        check = ["ip", "netns", "exec", NETNS, sys.executable, "-c", probe]
        if subprocess.run(check, capture_output=True, check=False).returncode == 0:
            return proc, port
        time.sleep(0.2)
    raise RuntimeError("the delay relay did not listen")


def remove_link() -> None:
    sh("ip", "link", "del", VETH_HOST, check=False)
    sh("ip", "netns", "del", NETNS, check=False)


def step_intervals(session, key: str, seconds: float) -> dict:
    """The body's control steps over ``seconds``: steps/s, and the gaps between steps (a gap of
    the body's 50 ms deadline or more means a window answered late or not at all)."""
    import numpy as np

    arrivals: list[float] = []
    sub = session.declare_subscriber(key, lambda _s: arrivals.append(time.perf_counter()))
    time.sleep(seconds)
    sub.undeclare()
    gaps = np.diff(arrivals) * 1000 if len(arrivals) > 1 else np.zeros(1)
    return {
        "rate": len(arrivals) / seconds,
        "gap_p50_ms": float(np.percentile(gaps, 50)),
        "gap_p99_ms": float(np.percentile(gaps, 99)),
        "deadline_gaps": int((gaps >= 50.0).sum()),
    }


def far_actors(kind: str, env: dict[str, str]) -> list[subprocess.Popen]:
    """The actors behind the link: 6 windows of body-0, or 2 CartPole env actors."""
    if kind == "windows":
        return [
            spawn(["-m", "seasnake.services.actors", "window", "--window", str(j)], env, NETNS)
            for j in range(6)
        ]
    return [spawn(env_actor_args(i), env, NETNS) for i in range(2)]


def measure_far(services: Services, kind: str, seconds: float) -> dict:
    if kind == "windows":
        return step_intervals(services.session, services.keys.body_step("body-0"), seconds)
    rate = count_over(
        services.session, services.keys.learner_gradients, GradientPacket, seconds, "env_steps"
    )
    return {"rate": rate}


def bench_distance(
    seconds: float, delays: list[float], topology: str, kinds: tuple[str, ...], far_env: dict
) -> list[dict]:
    """Per kind and delay: fresh services here (so the learner's staleness figures are this
    row's alone), a relay of that delay in the far namespace, the far actors behind it."""
    rows = []
    make_link()
    try:
        for kind in kinds:
            for delay in delays:
                rows.append(distance_row(kind, delay, topology, seconds, far_env))
                print(rows[-1], flush=True)
    finally:
        remove_link()
    return rows


def distance_row(kind: str, delay: float, topology: str, seconds: float, far_env: dict) -> dict:
    services = Services("CartPole-v1" if kind == "cartpole" else None, [HOST_IP])
    helpers: list[subprocess.Popen] = []
    actors: list[subprocess.Popen] = []
    try:
        if kind == "windows":
            body_args = ["-m", "seasnake.services.actors", "body", "--seed", "0"]
            helpers.append(spawn(body_args, services.env))
        relay, relay_port = spawn_delay(delay, services.port)
        helpers.append(relay)
        target = f"tcp/127.0.0.1:{relay_port}"
        if topology == "per-side":
            far_port = free_port()
            helpers.append(spawn_router([f"tcp/127.0.0.1:{far_port}"], target, NETNS))
            target = f"tcp/127.0.0.1:{far_port}"
        actors = far_actors(kind, {**services.env, **far_env, "SEASNAKE_ZENOH_CONNECT": target})
        count = 7 if kind == "windows" else 2
        wait_actors(services.session, services.keys, count, 12)
        time.sleep(3.0)
        window = learner_window(
            services.session, services.keys, seconds,
            lambda: measure_far(services, kind, seconds),
        )  # fmt: skip
    finally:
        halt(actors)
        halt(helpers[::-1])
        services.close()
    return {"kind": kind, "topology": topology, "delay_ms": delay, **window}


def end_load() -> float:
    return os.getloadavg()[0]


def gaps(value: dict) -> str:
    if "gap_p50_ms" not in value:
        return ""
    return (f" (step gap p50 {value['gap_p50_ms']:.1f} / p99 {value['gap_p99_ms']:.1f} ms, "
            f"{value['deadline_gaps']} >= 50 ms)")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("part", choices=["scaling", "distance"])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--counts", default="1,2,4,8")
    parser.add_argument("--delays", default="0,1,10", help="one-way ms added by the relay")
    parser.add_argument("--topology", choices=["direct", "per-side"], default="direct")
    parser.add_argument("--kinds", default="windows,cartpole", help="far actors: windows,cartpole")
    parser.add_argument(
        "--max-ahead", type=int, default=None,
        help="the far actors' learner-client max_ahead (default: the client's, 2)",
    )  # fmt: skip
    args = parser.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    load = os.getloadavg()
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    if args.part == "scaling":
        rows = bench_scaling(args.seconds, [int(c) for c in args.counts.split(",")])
        base = rows[0]["value"]
        print(
            f"started {started}; load average at start {load[0]:.2f}, end {os.getloadavg()[0]:.2f}"
        )
        print(
            "| CartPole actors | env steps/s | / 1 actor | learner updates/s | CPU cores: "
            "learner / router / replay / actors (sum) | machine busy cores (all users) |"
        )
        print("|---|---|---|---|---|---|")
        for row in rows:
            cpu = row["cpu"]
            print(f"| {row['actors']} | {row['value']:,.0f} | {row['value'] / base:.2f} | "
                  f"{row['updates_per_s']:,.0f} | {cpu['learner']:.2f} / {cpu['router']:.2f} / "
                  f"{cpu['replay']:.2f} / {cpu['actors']:.2f} | "
                  f"{cpu['machine']:.2f} |")  # fmt: skip
    else:
        far_env = {}
        if args.max_ahead is not None:
            far_env["SEASNAKE_LEARNER_CLIENT__MAX_AHEAD"] = str(args.max_ahead)
        delays = [float(d) for d in args.delays.split(",")]
        kinds = tuple(args.kinds.split(","))
        rows = bench_distance(args.seconds, delays, args.topology, kinds, far_env)
        print(
            f"started {started}; load average at start {load[0]:.2f}, end {os.getloadavg()[0]:.2f}"
        )
        print(
            "| far actors | topology | one-way delay | rate | learner updates/s "
            "| lag p50 / p99 | own lag p99 | stale | publish->applied p50 / p99 ms |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        for row in rows:
            unit = "control steps/s" if row["kind"] == "windows" else "env steps/s"
            print(f"| {'6 windows' if row['kind'] == 'windows' else '2 CartPole env'} | "
                  f"{row['topology']} | {row['delay_ms']:g} ms | "
                  f"{row['value']['rate']:,.1f} {unit}{gaps(row['value'])} | "
                  f"{row['updates_per_s']:,.1f} | "
                  f"{row['lag_p50']} / {row['lag_p99']} | {row['own_lag_p99']} | {row['stale']} | "
                  f"{row['latency_p50_ms']:.1f} / {row['latency_p99_ms']:.1f} |")  # fmt: skip
    print(f"raw: {rows}")


if __name__ == "__main__":
    main()
