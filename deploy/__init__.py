"""The deployment assets, installed as package data: ``compose.yaml``, ``presets/``,
``Dockerfile`` and the project's own trial database ``trials/hardware-trials.mcap``.

``seasnake up`` reads the installed copies, so it runs from any folder. ``TRIAL_DB`` holds the
robot's 16 hardware trials (8 compliant, 8 learned) as ``seasnake trials import`` writes them from
the raw ``.snake`` logs (``tests/test_shipped_trials.py`` re-imports and compares); the replay
service of compose.yaml ingests it, so every preset, the image and compose train on it.
"""

from pathlib import Path

COMPOSE_FILE = Path(__file__).resolve().with_name("compose.yaml")
PRESETS_DIR = COMPOSE_FILE.with_name("presets")
TRIALS_DIR = COMPOSE_FILE.with_name("trials")
TRIAL_DB = TRIALS_DIR / "hardware-trials.mcap"
# Where the image (deploy/Dockerfile) and compose.yaml's replay service see TRIAL_DB.
IMAGE_TRIALS_DIR = "/opt/seasnake/trials"
