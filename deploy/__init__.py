"""The deployment assets, installed as package data: ``compose.yaml``, ``presets/``, ``Dockerfile``.

``seasnake up`` reads the installed copies, so it runs from any folder.
"""

from pathlib import Path

COMPOSE_FILE = Path(__file__).resolve().with_name("compose.yaml")
PRESETS_DIR = COMPOSE_FILE.with_name("presets")
