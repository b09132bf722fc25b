"""Installs the repository's top-level folders under one ``seasnake`` import namespace.

``common/``, ``services/``, ``cli/`` and ``deploy/`` stay where a reader of the repository expects
them, and are installed as ``seasnake.common``, ``seasnake.services``, ``seasnake.cli`` and
``seasnake.deploy`` (the compose file, presets and the shipped trial database as package data),
so nothing of this project lands in site-packages under a generic top-level name. The rest of the
metadata is in pyproject.toml.
"""

from setuptools import find_packages, setup

ROOTS = ("common", "services", "cli", "deploy")
FOUND = find_packages(include=[*ROOTS, *(f"{root}.*" for root in ROOTS)])

setup(
    packages=[f"seasnake.{name}" for name in FOUND],
    package_dir={f"seasnake.{root}": root for root in ROOTS},
    package_data={
        "seasnake.deploy": ["compose.yaml", "Dockerfile", "presets/*.yaml", "trials/*.mcap"],
    },
)
