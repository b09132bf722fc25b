"""`make up`'s session (`seasnake up`, default preset) is the snake: offline window workers train
the window policy from the shipped hardware trials and a cached simulated database through the
real services, then the policy, the compliant controller and the open loop are scored on the
same simulated peg arrays, all printed with a paired comparison, Figure 4 written."""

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


# 25 s of training, then 40 simulated 15-s trials on a busy machine (the simulated database is
# the fixture's)
@pytest.mark.timeout(1500)
def test_default_session_trains_the_window_policy_and_scores_it_against_compliant(
    tmp_path: Path, namespace: str, default_sim_database: Path
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    result = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "up", "--duration", "25", "--listen",
         endpoint, "--run-dir", str(tmp_path), "--namespace", namespace],
        cwd=REPO, env={**os.environ}, capture_output=True, text=True, timeout=1450,
    )  # fmt: skip
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "preset 'default'" in output
    assert re.search(r"stopped: .*offline\.1=0, offline\.2=0", output), output
    learner = re.search(r"learner: version (\d+), (\d+) updates", output)
    assert learner and int(learner.group(2)) > 0, output
    assert f"simulated trials: {default_sim_database} (cached)" in output
    verdict = re.search(
        r"evaluation: 10 simulated 15-s arrays \(seed 0\), cycles/m, lower is better: learned "
        r"vs compliant: (\d+\.\d) % (fewer|more) cycles/m \(ratio (\d\.\d+), 95 % CI "
        r"(\d\.\d+)-(\d\.\d+)\).* better on (\d+) of 10 arrays, Wilcoxon p = ([\d.e-]+)",
        output,
    )
    assert verdict, output
    ratio, low, high = (float(verdict.group(k)) for k in (3, 4, 5))
    assert low <= ratio <= high
    assert (verdict.group(2) == "fewer") == (ratio <= 1.0)  # said plainly, never "-317 % fewer"
    assert re.search(r"learned vs open loop: \d+\.\d % (fewer|more) cycles/m", output), output
    rows = {
        name: [float(v) for v in values.split()]
        for name, values in re.findall(
            r"^ +(learned|sampled|compliant|open loop): mean .*\| ([\d. ]+)$", output,
            flags=re.MULTILINE,
        )
    }  # fmt: skip
    assert set(rows) == {"learned", "sampled", "compliant", "open loop"}, output
    sampled = re.search(
        r"learned \(sampled\) vs compliant: \d+\.\d % (fewer|more) cycles/m", output
    )
    assert sampled, output
    # finite scores above 1 on every array; no upper bound for a policy trained for 25 s,
    # which may jam in an array (the calibrated simulator's open loop reaches 48)
    assert all(len(v) == 10 and min(v) > 1.0 for v in rows.values()), rows
    assert 1.0 < sum(rows["compliant"]) / 10 < 10.0
    figure = tmp_path / "fig4.png"
    assert f"figure: {figure}" in output
    assert figure.read_bytes()[:4] == b"\x89PNG"
    assert processes_with_env("SEASNAKE_NAMESPACE", namespace) == []
