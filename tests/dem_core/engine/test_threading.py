"""The engine's parallel kernels run on numba's OpenMP layer (the one measured), not on TBB
even where a TBB library is installed (numba's own order would pick it first)."""

import numba
import pytest

import dem_core  # sets the layer priority on import
from dem_core.engine.simulation import Simulation, SimulationParameters
from dem_core.engine.world import WorldBuilder
from tests.support.bodies import box


@pytest.mark.skipif(dem_core.THREADING_LAYER_CHOSEN_BY_USER,
                    reason="the user chose the threading layer")
def test_parallel_kernels_use_the_openmp_layer_first(monkeypatch):
    assert numba.config.THREADING_LAYER_PRIORITY[0] == "omp"
    # numba re-reads its configuration when a NUMBA_* variable changes: the order must survive
    monkeypatch.setenv("NUMBA_DEBUG_CACHE", "0")
    numba.njit(lambda x: x + 1)(1)
    assert numba.config.THREADING_LAYER_PRIORITY[0] == "omp"
    wb = WorldBuilder()
    wb.add_body(box(0.1, 0.1, 0.02), position=(0, 0, 0.011), density=900.0, young_modulus=1e5,
                friction=0.5)
    wb.add_plane(normal=(0, 0, 1), point=(0, 0, 0), young_modulus=1e5, friction=0.5)
    Simulation(wb.build(), SimulationParameters(), effects=("gravity",)).step(2)
    assert numba.threading_layer() in ("omp", "workqueue")
