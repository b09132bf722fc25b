"""The installed distribution as a user gets it: ``pip install .`` into a fresh virtual env, then,
from a folder outside the repository and with no project import, ``gymnasium.make`` of the
seasnake ids, ``seasnake up --help`` and a 20-second ``seasnake up``.

Offline and fast: the fresh env gets only this project (``--no-deps --no-build-isolation``);
its dependencies are the test interpreter's, appended to its path by a ``.pth`` line (a plain
path line: that folder's own ``.pth`` files, such as the editable install's finder, do not run,
so nothing of the repository leaks into the fresh env).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from processes import REPO, free_endpoint

SOURCES = ("setup.py", "pyproject.toml", "MANIFEST.in", "README.md", "common", "services", "cli",
           "deploy")  # fmt: skip


def _run(argv: list[str], cwd: Path, env: dict[str, str], timeout: float = 300) -> str:
    done = subprocess.run(
        argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    assert done.returncode == 0, f"{argv} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return done.stdout + done.stderr


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, dict[str, str], Path]:
    """A fresh venv with ``pip install .`` of a copy of the sources; (bin dir, env, cwd)."""
    root = tmp_path_factory.mktemp("packaging")
    source = root / "source"
    source.mkdir()
    for name in SOURCES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, source / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, source / name)
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    (Path(purelib) / "zz-test-dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {key: value for key, value in os.environ.items()
           if not key.startswith(("SEASNAKE_", "PYTHON", "VIRTUAL_ENV"))}  # fmt: skip
    elsewhere = root / "elsewhere"
    elsewhere.mkdir()
    _run([str(python), "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
          str(source)], elsewhere, env)  # fmt: skip
    installed = Path(purelib)
    assert (installed / "seasnake-gymnasium.pth").is_file()
    assert not any((installed / name).exists() for name in ("common", "services", "cli"))
    return venv / "bin", env, elsewhere


def test_gymnasium_makes_the_seasnake_envs_with_no_project_import(installed) -> None:
    bin_dir, env, elsewhere = installed
    script = """
import json, sys
at_start = sorted(m for m in sys.modules if m.startswith(("gymnasium", "seasnake")))
import gymnasium
env = gymnasium.make("seasnake/SnakeWindows-v0", episode_seconds=1.0)
obs, _ = env.reset(seed=0)
env.close()
from importlib.metadata import entry_points
plugins = [e.value for e in entry_points(group="gymnasium.envs") if e.name == "__root__"]
import seasnake.common
print("REPORT", json.dumps({"at_start": at_start, "shape": list(obs.shape), "plugins": plugins,
                  "from": seasnake.common.__file__}))
"""
    out = _run([str(bin_dir / "python"), "-c", script], elsewhere, env)
    (line,) = [line for line in out.splitlines() if line.startswith("REPORT ")]
    report = json.loads(line.removeprefix("REPORT "))
    # at interpreter start only the hook is loaded: never gymnasium, never the environments
    assert report["at_start"] == ["seasnake", "seasnake.common", "seasnake.common.gym_registration"]
    assert report["shape"] == [6, 7]
    assert report["plugins"] == ["seasnake.common.gym_registration:register_envs"]
    assert str(REPO) not in report["from"]  # the installed copy, not the repository


def test_seasnake_up_runs_from_outside_the_repository(installed, default_sim_database) -> None:
    bin_dir, env, elsewhere = installed
    assert "--preset" in _run([str(bin_dir / "seasnake"), "up", "--help"], elsewhere, env)
    run_dir = elsewhere / "run"
    out = _run(
        [str(bin_dir / "seasnake"), "up", "--duration", "20", "--listen", free_endpoint(),
         "--run-dir", str(run_dir)],
        elsewhere, env, timeout=600,
    )  # fmt: skip
    assert "stopped:" in out and "learner=0" in out and "replay=0" in out, out
    record = json.loads((run_dir / "settings" / "replay.json").read_text())
    assert record["settings"]["ReplaySettings"]["data_dir"].startswith(str(run_dir))
