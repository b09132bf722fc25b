"""`make up`'s session (`seasnake up`, default preset) is the snake: offline window workers train
the window policy from the shipped trial database through the real services, then the policy
and the compliant controller are scored on simulated peg arrays, both printed, Figure 4 written."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import free_port
from processes import REPO
from session_helpers import processes_with_env


@pytest.mark.timeout(900)  # 25 s of training, then 6 simulated 15-s trials on a busy machine
def test_default_session_trains_the_window_policy_and_scores_it_against_compliant(
    tmp_path: Path, namespace: str
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    result = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "up", "--duration", "25", "--listen",
         endpoint, "--run-dir", str(tmp_path), "--namespace", namespace],
        cwd=REPO, env={**os.environ}, capture_output=True, text=True, timeout=880,
    )  # fmt: skip
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "preset 'default'" in output
    assert re.search(r"stopped: .*offline\.1=0, offline\.2=0", output), output
    learner = re.search(r"learner: version (\d+), (\d+) updates", output)
    assert learner and int(learner.group(2)) > 0, output
    scores = re.search(
        r"evaluation: 3 simulated 15-s trials, cycles/m \(lower is better\): "
        r"learned (\d+\.\d+) \(var [\d.]+\), compliant (\d+\.\d+)",
        output,
    )
    assert scores, output
    # a finite score above 1 (the regex takes no inf/nan); no upper bound for a policy trained
    # for 25 s, which may jam in an array (the calibrated simulator's open loop reaches 48)
    assert float(scores.group(1)) > 1.0 and 1.0 < float(scores.group(2)) < 10.0
    assert len(re.search(r"per trial, learned: +([\d. ]+)", output).group(1).split()) == 3
    figure = tmp_path / "fig4.png"
    assert f"figure: {figure}" in output
    assert figure.read_bytes()[:4] == b"\x89PNG"
    assert processes_with_env("SEASNAKE_NAMESPACE", namespace) == []
