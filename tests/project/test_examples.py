"""The runnable example systems in examples/ (README points at them) against closed forms."""
from __future__ import annotations

import importlib.util
import pytest

from tests.support.shipped import REPO_ROOT

EXAMPLES = REPO_ROOT / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_heave_spring_period_matches_closed_form(capsys):
    import math
    measured = _load("heave_spring").main(["--h", "0.005", "--periods", "4"])
    assert measured == pytest.approx(2 * math.pi * math.sqrt(1433.13 / 44000.0), rel=1e-3)
    assert "closed form" in capsys.readouterr().out


def test_open_water_self_propulsion_reaches_thrust_resistance_balance(capsys):
    v = _load("open_water_self_propulsion").main(["--time", "400", "--h", "0.1"])
    out = capsys.readouterr().out
    total = float(out.split("(sum ")[1].split(" N")[0])
    assert 0.5 < v < 10.0          # ahead, at a finite speed
    assert abs(total) < 1e-3 * 105  # steady: the net surge force vanishes
