"""DEM engine for convex polyhedral rubble ice: geometry, contact, forces, integration, scenes.

Knows nothing of FMI or co-simulation.

Threads: the kernels run on NUMBA_NUM_THREADS threads (default: all cores) with numba's OpenMP
layer, whose threads spin briefly between the ~10 parallel regions of a step. That is fastest on
cores of its own. Measured side by side in one run (dense pack, N = 2000, 2 cores, before later
kernel work: README gives the current figures): 301 000 particle-steps/s with the default
spinning, 195 000 with OMP_WAIT_POLICY=PASSIVE (every region waits for sleeping threads to
wake), 189 000 on one thread. When another busy process shares the cores, spinning threads
stall each other (75 000): then set NUMBA_NUM_THREADS to the number of free cores.

The OpenMP layer is asked for first (then workqueue, then TBB) unless NUMBA_THREADING_LAYER or
NUMBA_THREADING_LAYER_PRIORITY says otherwise: numba's own order puts TBB first whenever a TBB
library is on the machine (Debian's yade package brings one), and under TBB the test suite hung
in a parallel region here, besides running a layer nobody measured. The order is set in the
environment (NUMBA_THREADING_LAYER_PRIORITY), not only in numba.config: numba re-reads its
configuration from the environment whenever a NUMBA_* variable changes (say a script sets
NUMBA_NUM_THREADS after this import), and that reset the order to TBB first.
THREADING_LAYER_CHOSEN_BY_USER tells whether the user had set either variable.
"""
import importlib as _importlib
import os as _os
import sys as _sys

THREADING_LAYER_CHOSEN_BY_USER = bool(_os.environ.get("NUMBA_THREADING_LAYER") or
                                      _os.environ.get("NUMBA_THREADING_LAYER_PRIORITY"))
if not THREADING_LAYER_CHOSEN_BY_USER:
    _os.environ["NUMBA_THREADING_LAYER_PRIORITY"] = "omp workqueue tbb"
    if "numba" in _sys.modules:  # imported before us: it read its configuration already
        _sys.modules["numba"].config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]

#: the package's public names and their homes, imported on first use: a light user of one
#: module (models' atomic writes inside an FMU) does not load numba and the kernels
_PUBLIC = {
    "MassProperties": "engine.mass", "batched_mass_properties": "engine.mass",
    "mass_properties": "engine.mass",
    "RubblePiece": "rubble.shapes", "RubbleSet": "rubble.shapes", "generate_rubble": "rubble.shapes",
    "ConvexGeometry": "engine.geometry", "pack_polyhedra": "engine.geometry",
    "OverlapResult": "engine.overlap", "overlap": "engine.overlap",
    "SimulationError": "engine.errors",
    "Simulation": "engine.simulation", "SimulationParameters": "engine.simulation",
    "World": "engine.world", "WorldBuilder": "engine.world",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name):
    home = _PUBLIC.get(name)
    if home is None:
        raise AttributeError(f"module 'dem_core' has no attribute {name!r}")
    value = getattr(_importlib.import_module(f"dem_core.{home}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
