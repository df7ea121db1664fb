"""The engine's parallel kernels run on numba's OpenMP layer (the one measured), not on TBB
even where a TBB library is installed (numba's own order would pick it first)."""
import os

import numba
import pytest

import dem_core  # noqa: F401  (sets the layer priority on import)
from dem_core.simulation import Simulation, SimulationParameters
from dem_core.world import WorldBuilder
from test_dem_physics import box


@pytest.mark.skipif(bool(os.environ.get("NUMBA_THREADING_LAYER")
                         or os.environ.get("NUMBA_THREADING_LAYER_PRIORITY")),
                    reason="the user chose the threading layer")
def test_parallel_kernels_use_the_openmp_layer_first():
    assert numba.config.THREADING_LAYER_PRIORITY[0] == "omp"
    wb = WorldBuilder()
    wb.add_body(box(0.1, 0.1, 0.02), position=(0, 0, 0.011), density=900.0, young_modulus=1e5,
                friction=0.5)
    wb.add_plane(normal=(0, 0, 1), point=(0, 0, 0), young_modulus=1e5, friction=0.5)
    Simulation(wb.build(), SimulationParameters(), effects=("gravity",)).step(2)
    assert numba.threading_layer() in ("omp", "workqueue")
