"""The installed distribution as a user gets it: ``pip install .`` into a fresh virtual env, then,
from a folder outside the repository and with no project import, ``gymnasium.make`` of the
seasnake ids, ``seasnake up --help`` and a 20-second ``seasnake up``; and the README's editable
install (``pip install -e .`` into another fresh env), where ``import seasnake`` or of any env
module registers the ids.

Offline and fast: each fresh env gets only this project (``--no-deps --no-build-isolation``);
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

SOURCES = ("setup.py", "pyproject.toml", "MANIFEST.in", "README.md", "package", "common",
           "services", "cli", "deploy")  # fmt: skip


def _run(argv: list[str], cwd: Path, env: dict[str, str], timeout: float = 300) -> str:
    done = subprocess.run(
        argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    assert done.returncode == 0, f"{argv} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return done.stdout + done.stderr


def _fresh_install(root: Path, editable: bool) -> tuple[Path, dict[str, str], Path, Path]:
    """A fresh venv with ``pip install [-e] .`` of a copy of the sources at ``root``;
    (bin dir, env, cwd outside the sources, site-packages)."""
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
          *(["-e"] if editable else []), str(source)], elsewhere, env)  # fmt: skip
    return venv / "bin", env, elsewhere, Path(purelib)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, dict[str, str], Path]:
    """A fresh venv with ``pip install .`` of a copy of the sources; (bin dir, env, cwd)."""
    bin_dir, env, elsewhere, installed = _fresh_install(tmp_path_factory.mktemp("packaging"), False)
    assert (installed / "seasnake-gymnasium.pth").is_file()
    assert not any((installed / name).exists() for name in ("common", "services", "cli"))
    return bin_dir, env, elsewhere


@pytest.fixture(scope="module")
def editable(tmp_path_factory) -> tuple[Path, dict[str, str], Path, Path]:
    """A fresh venv with ``pip install -e .`` (the README's ``make setup``) of a copy of the
    sources; (bin dir, env, cwd, the copy)."""
    root = tmp_path_factory.mktemp("editable")
    bin_dir, env, elsewhere, installed = _fresh_install(root, True)
    assert not (installed / "seasnake-gymnasium.pth").exists()  # editable: no hook at start
    return bin_dir, env, elsewhere, root / "source"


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
plugins = [e.value for e in entry_points(group="gymnasium.envs") if e.dist.name == "seasnake"]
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
    assert report["plugins"] == []  # one registration: gymnasium >= 1.0 loads no plugins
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


EDITABLE_MAKE = """
import json, sys
{imports}
import gymnasium
from gymnasium.envs.registration import registry
ids = sorted(i for i in registry if i.startswith("seasnake/"))
env = gymnasium.make("seasnake/SnakeWindows-v0", episode_seconds=1.0)
obs, _ = env.reset(seed=0)
env.close()
import seasnake, seasnake.common.gym_registration as registration
print("REPORT", json.dumps({{"ids": ids, "declared": sorted(registration.ENVS),
                  "shape": list(obs.shape), "from": seasnake.__file__}}))
"""


@pytest.mark.parametrize(
    "imports",
    ["import seasnake", "import seasnake.common.envs.snake3joint", "import seasnake.common.bus"],
)
def test_editable_install_registers_every_env_on_import_of_seasnake(editable, imports) -> None:
    """``import seasnake``, of an env module or of any other seasnake module, before or after
    gymnasium: every declared id is registered and ``gymnasium.make`` works."""
    bin_dir, env, elsewhere, source = editable
    for first in (imports, f"import gymnasium\n{imports}"):
        script = EDITABLE_MAKE.format(imports=first)
        out = _run([str(bin_dir / "python"), "-c", script], elsewhere, env)
        (line,) = [line for line in out.splitlines() if line.startswith("REPORT ")]
        report = json.loads(line.removeprefix("REPORT "))
        assert report["ids"] == report["declared"] and len(report["ids"]) == 6, report
        assert report["shape"] == [6, 7]
        assert report["from"] == str(source / "package" / "__init__.py")  # the editable copy
