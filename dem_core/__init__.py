"""DEM engine for convex polyhedral rubble ice: geometry, contact, forces, integration, scenes.

Knows nothing of FMI or co-simulation.

Threads: a time step runs about ten short numba parallel regions (OpenMP layer). OpenMP's default
"active" wait makes idle threads spin, and when the cores are shared with any other busy process
the spinning and the preempted threads stall every region (measured on 2 cores with one other
busy process: 27 000 instead of 181 000 particle-steps/s). So this package sets
OMP_WAIT_POLICY=PASSIVE before the thread pool starts, unless the user has set it.
"""
import os as _os

_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from dem_core.mass import MassProperties, batched_mass_properties, mass_properties
from dem_core.rubble import RubblePiece, RubbleSet, generate_rubble

__all__ = ["MassProperties", "RubblePiece", "RubbleSet", "batched_mass_properties",
           "generate_rubble", "mass_properties"]

from dem_core.geometry import ConvexGeometry, pack_polyhedra  # noqa: E402
from dem_core.overlap import OverlapResult, overlap  # noqa: E402

__all__ += ["ConvexGeometry", "OverlapResult", "overlap", "pack_polyhedra"]

from dem_core.errors import SimulationError  # noqa: E402
from dem_core.simulation import Simulation, SimulationParameters  # noqa: E402
from dem_core.world import World, WorldBuilder  # noqa: E402

__all__ += ["Simulation", "SimulationError", "SimulationParameters", "World", "WorldBuilder"]
