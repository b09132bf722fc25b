"""Ctrl-C during `seasnake up`'s closing evaluation (the processes are already stopped by then)
ends the session with one line and exit code 130, not a KeyboardInterrupt traceback; the
checkpoint line is still printed."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import threading
from pathlib import Path

from conftest import free_port
from processes import start, stop, wait_until

# router + a CartPole learner that checkpoints (at version 0) when the session stops it
COMPOSE = """\
services:
  router: {image: 'eclipse/zenoh:1.10.0', labels: {org.seasnake.local: router}}
  learner:
    command: [seasnake, learner, --env, CartPole-v1, --checkpoint-dir, /data/checkpoints]
    volumes: ['checkpoints:/data/checkpoints']
    labels: {org.seasnake.status-key: learner/status}
volumes: {checkpoints: {}}
"""
# an evaluation far longer than the test: it is only ever ended by the Ctrl-C
PRESET = "duration: 600\nevaluation: {kind: gym, env: CartPole-v1, episodes: 1000000}\n"


class OutputLines:
    """The lines a process prints, collected by a thread as they come."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._thread.start()

    def _read(self, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            self.lines.append(raw.decode(errors="replace").rstrip("\n"))

    def has(self, pattern: str) -> bool:
        return any(re.search(pattern, line) for line in list(self.lines))

    def text(self) -> str:
        self._thread.join(timeout=10)
        return "\n".join(self.lines)


def test_ctrl_c_during_the_closing_evaluation_ends_cleanly(tmp_path: Path, namespace: str) -> None:
    compose, preset = tmp_path / "compose.yaml", tmp_path / "long-eval.yaml"
    compose.write_text(COMPOSE)
    preset.write_text(PRESET)
    run_dir = tmp_path / "run"
    up = start(
        ["-m", "seasnake.cli.app", "up", "-f", str(compose), "--preset", str(preset),
         "--listen", f"tcp/127.0.0.1:{free_port()}", "--run-dir", str(run_dir),
         "--namespace", namespace],
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    output = OutputLines(up)
    try:
        wait_until(
            lambda: output.has(r"version \d+ \|") or up.poll() is not None,
            120, what="the learner answering status",
        )  # fmt: skip
        assert up.poll() is None, output.text()
        os.killpg(up.pid, signal.SIGINT)  # the first Ctrl-C: stop the session
        wait_until(
            lambda: output.has("^evaluating the final checkpoint") or up.poll() is not None,
            90, what="the closing evaluation to start",
        )  # fmt: skip
        assert up.poll() is None, output.text()
        os.killpg(up.pid, signal.SIGINT)  # the second: during the evaluation
        up.wait(timeout=60)
    finally:
        if up.poll() is None:
            stop(up, sig=signal.SIGKILL)
    text = output.text()
    assert up.returncode == 130, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert "stopping (SIGINT)" in text
    checkpoints = sorted((run_dir / "checkpoints").glob("*.pt"))
    assert checkpoints, text
    assert f"checkpoint: {checkpoints[-1]}" in text
    interrupted = [line for line in output.lines if "interrupted (Ctrl-C)" in line]
    assert interrupted == [
        "seasnake up: interrupted (Ctrl-C) after the processes stopped; evaluation skipped"
    ]
    assert output.lines[-1] == interrupted[0]  # nothing after it: no evaluation line
