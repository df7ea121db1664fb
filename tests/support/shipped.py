"""Paths of the shipped scenes and ridges (scenes/ in this checkout), found from this file, not
from the working directory, so the tests run from any folder."""
from pathlib import Path

#: the repository's root folder (tests/support/shipped.py is two folders down)
REPO_ROOT = Path(__file__).resolve().parents[2]
SCENES_DIR = REPO_ROOT / "scenes"
RIDGES_DIR = SCENES_DIR / "ridges"
SWEEPS_DIR = SCENES_DIR / "sweeps"

PUNCH_SMALL_SCENE = SCENES_DIR / "punch_small.toml"
SHIP_SMALL_SCENE = SCENES_DIR / "ship_small.toml"
#: the built ridge shipped with ship_small (163 pieces)
SHIP_SMALL_RIDGE = RIDGES_DIR / "ship_small.npz"
