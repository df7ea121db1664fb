"""The benchmark scenes stay inside the contact law's range of validity (benchmarks/dense_pack.py).

Six dry layers of Table 8 rubble (Y = 90.9 kPa) crushed small pieces wedged under big tilted
ones past the guard's 50 % overlap at t = 0.08-0.12 s for N = 500, 1000 and 2000, so
``dense_pack --dry`` stopped with an error; its dry pack is three layers deep since.
"""
import dataclasses
import importlib.util

import pytest

from dem_core.engine.errors import SimulationError
from dem_core.engine.simulation import Simulation
from tests.support.shipped import REPO_ROOT


def _dense_pack():
    path = REPO_ROOT / "benchmarks" / "dense_pack.py"
    spec = importlib.util.spec_from_file_location("dense_pack_benchmark", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _with_overlap_limit(sim, limit):
    params = dataclasses.replace(sim.params, max_overlap_fraction=limit)
    return Simulation(sim.world, params, effects=sim.effects)


def test_dry_pack_drops_without_crushing_pieces():
    dense_pack = _dense_pack()
    # measured peak: 0.20-0.25 of a piece's volume at t ~ 0.07 s (impacts of pieces that fall
    # into holes of the layer below), none above 0.25 up to 0.6 s
    sim = _with_overlap_limit(dense_pack.build(500, True, 0), 0.35)
    sim.step(int(0.15 / sim.dt))  # past the six-layer failure
    assert sim.contact_count > 500


def test_six_dry_layers_do_crush_small_pieces():
    """The reason for the three layers: with six, the guard stops the run (same seed)."""
    dense_pack = _dense_pack()
    sim = dense_pack.build(500, True, 0, pack_depth=0.12)
    with pytest.raises(SimulationError, match="deep overlap"):
        sim.step(int(0.25 / sim.dt))  # it stops at t = 0.08-0.12 s
