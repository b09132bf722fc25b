"""Installs the repository's top-level folders under one ``seasnake`` import namespace.

``common/``, ``services/``, ``cli/`` and ``deploy/`` stay where a reader of the repository expects
them, and are installed as ``seasnake.common``, ``seasnake.services``, ``seasnake.cli`` and
``seasnake.deploy`` (the compose file, presets and the shipped trial database as package data),
so nothing of this project lands in site-packages under a generic top-level name. The package
itself is ``package/`` (its ``__init__.py``: importing it registers the gymnasium ids). The rest
of the metadata is in pyproject.toml.

One file goes to the top of site-packages: ``seasnake-gymnasium.pth``, which imports ``seasnake``
at interpreter start, so that a non-editable install registers the ``seasnake/*`` gymnasium ids
with no project import (gymnasium >= 1.0 no longer loads plugin entry points; see
``common/gym_registration.py``). It is copied in by :class:`BuildPy`; an editable install has no
``.pth`` of its own, there ``import seasnake`` (or of any ``seasnake.*`` module) registers.
"""

from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

ROOTS = ("common", "services", "cli", "deploy")
FOUND = find_packages(include=[*ROOTS, *(f"{root}.*" for root in ROOTS)])
PTH = Path("package") / "seasnake-gymnasium.pth"


class BuildPy(build_py):
    """``build_py`` that also puts the gymnasium hook's ``.pth`` at the root of the build."""

    def run(self) -> None:
        super().run()
        self.copy_file(str(PTH), str(Path(self.build_lib) / PTH.name), preserve_mode=0)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        return [*super().get_outputs(include_bytecode), str(Path(self.build_lib) / PTH.name)]


setup(
    packages=["seasnake", *(f"seasnake.{name}" for name in FOUND)],
    package_dir={"seasnake": "package", **{f"seasnake.{root}": root for root in ROOTS}},
    package_data={
        "seasnake.deploy": ["compose.yaml", "Dockerfile", "presets/*.yaml", "trials/*.mcap"],
    },
    cmdclass={"build_py": BuildPy},
)
