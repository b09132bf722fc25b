"""The original structure as a baseline: A3C as the reference code ran it, against the service.

The paper's released code ran its 6 window workers as Python threads in one process: one global
network, one shared Adam, each worker computing its gradient on a local copy synced from the
global weights before every episode and applying it to the global weights itself. This bench
rebuilds that structure from the project's own parts (nothing copied):

- the episodes: the shipped trial database (``deploy/trials/hardware-trials.mcap``) in the
  replay server's own index and sampler (``TrialIndex``, ``UniformEpisodeSampler``: a random
  trial, a random 89-step start, the worker's window);
- the loss: ``services/actors/offline.py``'s ``logged_batch`` and ``a3c.compute_gradient`` with
  the offline worker's defaults (``A3CSettings().for_logged_data()``);
- the shared optimizer: the learner's ``GradientApplier`` (the same Adam, lr 1e-4, clipping at
  norm 40, seed 0 initial weights), called by the threads under one lock.

Against it: the real service (``services/experiments/training.py``: ``seasnake up`` with the
learner, replay ingesting the same database, and 6 ``offline`` workers, one per window) for the
same wall-clock (the threads run half before and half after the service, so both see the same
background load). Reported: episodes learned per second (one episode = one window's 89-step
episode turned into one gradient), and both final policies' cycles per metre on the same fixed
arrays (``common/evaluation.py``, set A: seed 0), with the open loop as the floor.

    .venv/bin/python bench/a3c_threads.py [--seconds 120] [--eval-trials 6] [--eval-seconds 15]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]

from seasnake.common.checkpoints import save_checkpoint  # noqa: E402
from seasnake.common.evaluation import OPEN_LOOP, evaluate_many  # noqa: E402
from seasnake.common.messages.learner import GradientPacket  # noqa: E402
from seasnake.common.messages.replay import EpisodeRequest  # noqa: E402
from seasnake.common.model import ActorCritic, window_policy_spec  # noqa: E402
from seasnake.common.window_mdp import EPISODE_LENGTH  # noqa: E402
from seasnake.services.actors.a3c import compute_gradient  # noqa: E402
from seasnake.services.actors.offline import logged_batch  # noqa: E402
from seasnake.services.actors.settings import A3CSettings  # noqa: E402
from seasnake.services.learner.apply import GradientApplier, Rejected  # noqa: E402
from seasnake.services.learner.settings import LearnerSettings  # noqa: E402
from seasnake.services.replay.index import TrialIndex  # noqa: E402
from seasnake.services.replay.ingest import load_file  # noqa: E402
from seasnake.services.replay.samplers import UniformEpisodeSampler  # noqa: E402

TRIALS = REPO / "deploy" / "trials" / "hardware-trials.mcap"
WINDOWS = 6


def trial_index(path: Path) -> TrialIndex:
    """The replay server's episode index over one trial database."""
    index = TrialIndex()
    for trial in load_file(path):
        index.add(trial, trial.content_digest())
    return index


class SharedA3C:
    """One global network and one shared Adam (the learner's applier), used by every thread."""

    def __init__(self, seed: int = 0) -> None:
        defaults = LearnerSettings()
        self.applier = GradientApplier(
            window_policy_spec(),
            lr=defaults.lr,
            eps=defaults.adam_eps,
            max_grad_norm=defaults.max_grad_norm,
            max_staleness=defaults.max_staleness,
            max_own_lag=defaults.max_own_lag,
            seed=seed,
        )
        self.lock = threading.Lock()
        self.rejected = 0

    def pull(self, local: ActorCritic) -> int:
        """Copy the global weights into a worker's local network; their version."""
        with self.lock:
            local.load_flat_params(self.applier.theta.detach().numpy())
            return self.applier.version

    def apply(self, worker: str, seq: int, version: int, grad: np.ndarray) -> None:
        packet = GradientPacket(actor_id=worker, actor_kind="offline", seq=seq,
                                weights_version=version)  # fmt: skip
        with self.lock:
            try:
                self.applier.apply(packet, {"grad": grad})
            except Rejected:  # counted, as the learner counts it
                self.rejected += 1


def run_threads(
    index: TrialIndex, seconds: float, seed: int, shared: SharedA3C | None = None
) -> tuple[dict, SharedA3C]:
    """6 worker threads, one per window, for ``seconds`` (continuing ``shared``'s training if
    given); the episodes they learned and the shared network."""
    torch.manual_seed(seed)
    shared = shared or SharedA3C(seed)
    settings = A3CSettings().for_logged_data()
    sampler = UniformEpisodeSampler()
    stop = threading.Event()
    episodes = [0] * WINDOWS
    first_seq = shared.applier.version  # packet numbers go on across calls (never repeated)

    def worker(window: int) -> None:
        rng = np.random.default_rng([seed, window, first_seq])
        local = ActorCritic(window_policy_spec())
        name = f"thread-{window}"
        while not stop.is_set():
            version = shared.pull(local)
            request = EpisodeRequest(count=1, length=EPISODE_LENGTH, window=window)
            _, arrays = sampler.sample(index, request, rng)
            obs, actions, returns = logged_batch(
                local, arrays["states"], arrays["actions"], arrays["rewards"], settings
            )
            grad, _ = compute_gradient(local, obs, actions, returns, settings)
            shared.apply(name, first_seq + episodes[window], version, grad)
            episodes[window] += 1

    threads = [threading.Thread(target=worker, args=(w,), daemon=True) for w in range(WINDOWS)]
    start, cpu = time.perf_counter(), time.process_time()
    for thread in threads:
        thread.start()
    stop.wait(seconds)
    stop.set()
    for thread in threads:
        thread.join()
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    result = {
        "train_s": wall,
        "cpu_s": cpu,
        "episodes": sum(episodes),
        "episodes_by_worker": episodes,
        "updates": shared.applier.version,
        "rejected": shared.rejected,
        "episodes_per_s": sum(episodes) / wall,
        "load": os.getloadavg()[0],
    }
    return result, shared


def combined(halves: list[dict]) -> dict:
    """The threads' two halves (before and after the service's run) as one run."""
    train_s = sum(h["train_s"] for h in halves)
    episodes = sum(h["episodes"] for h in halves)
    return {
        "train_s": train_s,
        "cpu_s": sum(h["cpu_s"] for h in halves),
        "episodes": episodes,
        "updates": halves[-1]["updates"],
        "rejected": halves[-1]["rejected"],
        "episodes_per_s": episodes / train_s,
        "halves": halves,
    }


def run_service(seconds: float, run_dir: Path, seed: int) -> dict:
    """The real service: ``seasnake up`` with learner, replay and 6 offline workers."""
    from seasnake.services.experiments.training import TrainingPlan, run_training

    plan = TrainingPlan(
        ingest=[TRIALS], budget_s=seconds, episodes_per_worker=10**9, seed=seed,
        checkpoint_every=10**6, status_every_s=5.0,
    )  # fmt: skip
    summary = run_training(plan, run_dir, echo=lambda line: print(line, flush=True))
    episodes = sum(summary["episodes_by_worker"].values())
    return {
        "train_s": summary["train_s"],
        "episodes": episodes,
        "episodes_by_worker": summary["episodes_by_worker"],
        "updates": summary["updates"],
        "gradients": summary["gradients"],
        "episodes_per_s": episodes / summary["train_s"],
        "checkpoint": summary["final_checkpoint"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0, help="training wall-clock each")
    parser.add_argument("--eval-trials", type=int, default=6)
    parser.add_argument("--eval-seconds", type=float, default=15.0)
    parser.add_argument("--eval-seed", type=int, default=0, help="the arrays (set A: 0)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="keep the run folder here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    out = args.out or Path(tempfile.mkdtemp(prefix="seasnake-a3c-threads-"))
    out.mkdir(parents=True, exist_ok=True)
    load_start = os.getloadavg()
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    index = trial_index(TRIALS)
    print(f"{len(index)} trials from {TRIALS.name}", flush=True)
    # the threads' training in two halves around the service's, so both see the same background
    first, shared = run_threads(index, args.seconds / 2, args.seed)
    print(f"threads, first half: {json.dumps(first)}", flush=True)
    service = run_service(args.seconds, out / "service", args.seed)
    print(f"service: {json.dumps(service)}", flush=True)
    second, shared = run_threads(index, args.seconds / 2, args.seed, shared)
    print(f"threads, second half: {json.dumps(second)}", flush=True)
    threads = combined([first, second])
    threads_ckpt = save_checkpoint(
        out / "threads.pt", model=shared.applier.synced_model(), optimizer=None,
        version=threads["updates"],
    )  # fmt: skip
    scores = evaluate_many(
        [str(threads_ckpt), service["checkpoint"], OPEN_LOOP],
        trials=args.eval_trials, seed=args.eval_seed, seconds=args.eval_seconds, workers=2,
        names=["threads (reference structure)", "seasnake (6 offline workers)", "open loop"],
    )  # fmt: skip
    load_end = os.getloadavg()
    print(f"started {started}; load average at start {load_start[0]:.2f}, end {load_end[0]:.2f}")
    print("| structure | training s | episodes | episodes/s | updates | cycles/m (mean ± sd) |")
    print("|---|---|---|---|---|---|")
    for label, run, score in (
        ("6 threads, one process, shared Adam", threads, scores[0]),
        ("seasnake: learner + replay + 6 offline processes", service, scores[1]),
    ):
        print(
            f"| {label} | {run['train_s']:.0f} | {run['episodes']:,} | "
            f"{run['episodes_per_s']:,.1f} | {run['updates']:,} | "
            f"{score.mean:.3f} ± {score.variance**0.5:.3f} |"
        )
    print(f"| open loop (no learning) | - | - | - | - | {scores[2].mean:.3f} ± "
          f"{scores[2].variance**0.5:.3f} |")  # fmt: skip
    ratio = service["episodes_per_s"] / threads["episodes_per_s"]
    print(f"service / threads episodes per second: {ratio:.2f}")
    cores = threads["cpu_s"] / threads["train_s"]
    print(
        f"threads process: {cores:.2f} cores busy on average (the GIL lets one thread run Python)"
    )
    document = {
        "started": started, "load_start": load_start, "load_end": load_end,
        "threads": threads, "service": service,
        "scores": {s.name: s.to_json() for s in scores}, "args": vars(args) | {"out": str(out)},
    }  # fmt: skip
    (out / "a3c_threads.json").write_text(json.dumps(document, indent=1, default=str))
    print(f"raw: {out / 'a3c_threads.json'}")


if __name__ == "__main__":
    main()
