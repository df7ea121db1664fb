"""Scene files (TOML) shipped with the package; `scene_path(name)` finds one by file name."""
from pathlib import Path

SCENE_DIR = Path(__file__).resolve().parent


def scene_path(name: str) -> Path:
    """Path of a shipped scene, e.g. ``scene_path("punch_small.toml")``."""
    path = SCENE_DIR / name
    if not path.is_file():
        available = ", ".join(sorted(p.name for p in SCENE_DIR.glob("*.toml")))
        raise FileNotFoundError(f"no shipped scene {name!r}; available: {available}")
    return path
