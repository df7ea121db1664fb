"""Where the ridge pushes on the hull (issue 31 part 3): the hull's regions and the names of the
per-part and per-region load columns.

The engine sums the contact force and area per hull part and per region from the contact pairs
it resolves (:meth:`dem_core.engine.simulation.Simulation.track_structure_contacts`); this module says
where the regions are. Along the ship body frame's x axis (forward, origin at the CG) the
waterline's aft end x_a and fore end x_f (the hull's surface cut at the design waterline, the
waterline at z = -initial CG z in the body frame) and the scene's ``ship.region_bounds``
(f1, f2, f3), fractions of L = x_f - x_a, give four stations:

    stern: x < x_a + f1 L;  midbody (parallel midbody): up to x_a + f2 L;
    shoulders: up to x_a + f3 L;  bow: beyond

(contacts aft of the waterline count to the stern, fore of it to the bow). Each station is split
into ``bottom`` (the contact normal within ``ship.region_bottom_angle_deg`` of the body z axis)
and ``side``: eight regions ``stern_bottom``, ``stern_side``, ..., ``bow_side``.
"""
from __future__ import annotations

import re

import numpy as np

__all__ = ["STATIONS", "load_columns", "region_names", "region_x", "waterline_extent"]

STATIONS = ("stern", "midbody", "shoulders", "bow")


def region_names() -> list[str]:
    """The eight region names, in the engine's region order (station, then bottom/side)."""
    return [f"{station}_{where}" for station in STATIONS for where in ("bottom", "side")]


def _surface(hull):
    if hull.mesh is not None:
        return np.asarray(hull.mesh.vertices, float), np.asarray(hull.mesh.triangles, np.int64)
    vertices, triangles, _ = hull.concatenated()
    return vertices, triangles


def waterline_extent(hull, z_waterline: float) -> tuple[float, float]:
    """(x_aft, x_fore) m, body frame: the x range of the hull's surface cut by the plane
    z = z_waterline (m, body frame); the whole hull's x range if the plane misses it."""
    vertices, triangles = _surface(hull)
    tri = vertices[triangles]                       # (T, 3, 3)
    xs = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        p, q = tri[:, i], tri[:, j]
        dz = q[:, 2] - p[:, 2]
        cross = ((p[:, 2] - z_waterline) * (q[:, 2] - z_waterline) <= 0.0) & (dz != 0.0)
        t = (z_waterline - p[cross, 2]) / dz[cross]
        xs.append(p[cross, 0] + t * (q[cross, 0] - p[cross, 0]))
    xs = np.concatenate(xs)
    if xs.size == 0:
        return float(vertices[:, 0].min()), float(vertices[:, 0].max())
    return float(xs.min()), float(xs.max())


def region_x(hull, z_waterline: float, bounds=(0.2, 0.6, 0.8)) -> np.ndarray:
    """The three station bounds (m, body frame x) for the engine: x_a + f L (module
    docstring)."""
    x_a, x_f = waterline_extent(hull, z_waterline)
    return x_a + np.asarray(bounds, dtype=float) * (x_f - x_a)


def _clean(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]+", "_", str(name)).strip("_") or "part"


def part_names(hull) -> list[str]:
    """Column-safe, unique names of the hull's parts (letters, digits, _); a name that would
    read as a region gets the prefix ``part_``."""
    regions = set(region_names())
    names, seen = [], set()
    for k, part in enumerate(hull.parts):
        name = _clean(part.name)
        if name in regions or name in seen:
            name = f"part_{k}_{name}"
        seen.add(name)
        names.append(name)
    return names


def load_columns(hull) -> list[str]:
    """The CSV columns of the loads, in order: for each part, then each region,
    ``ridge_fx_<name>``, ``ridge_fz_<name>`` (N, world axes, on the ship, mean over the step),
    ``covered_area_<name>`` (m^2, the contact law's overlap area summed over the touching
    pieces, mean over the step)."""
    return [f"{q}_{name}" for name in part_names(hull) + region_names()
            for q in ("ridge_fx", "ridge_fz", "covered_area")]
