"""Keel geometry of a scene and the rubble it holds: the trapezoid profile (Fig. 34), its areas
and volumes, the level-ice underside, and the piece counts (mean piece volume, by sampling the
rubble generator or from the basin-image statistics).

Functions of the scene's values only; :class:`dem_core.config.scene.RidgeParams` and
:class:`dem_core.config.scene.Scene` offer them as methods (``scene.ridge.solid_volume(rho_w)``,
``scene.particle_count()``). Conventions: :mod:`dem_core.config.scene`.
"""
from __future__ import annotations

__all__ = ["POLYGON_AREA_FILL_MEASURED", "RUBBLE_EDGES_BETA", "RUBBLE_LENGTH_BETA",
           "RUBBLE_WIDTH_BETA", "estimated_piece_count", "half_width_at", "keel_volume",
           "level_ice_underside", "mean_piece_volume", "particle_count", "profile_area",
           "rubble_profile_area", "rubble_profile_volume", "solid_volume"]

# Rubble distributions (source §3.4.1, SPEC §2): AABB width/length in metres ~ Beta(a, b);
# edge count = round(10 * Beta(a, b)) clamped to [4, 8].
RUBBLE_WIDTH_BETA = (6.22, 72.09)
RUBBLE_LENGTH_BETA = (6.47, 73.89)
RUBBLE_EDGES_BETA = (14.16, 12.23)
# Measured mean ratio of piece area to its AABB area from the basin images (§3.4.2: "on
# average ... 65%"). Used for the particle count only when dem_core.rubble.shapes is unavailable.
POLYGON_AREA_FILL_MEASURED = 0.65


# -- the keel profile (ridge: a dem_core.config.scene.RidgeParams) ------------------------------------
def profile_area(ridge) -> float:
    """Full trapezoid cross-section from the waterline (z = 0) to the keel bottom, m²."""
    return 0.5 * (ridge.width_waterline + ridge.keel_width) * ridge.keel_height


def keel_volume(ridge) -> float:
    """Full trapezoid from the waterline down, including voids, m³ (the rubble fills only
    the part below the level-ice underside: :func:`rubble_profile_volume`)."""
    return profile_area(ridge) * ridge.length


def rubble_profile_area(ridge, water_density: float) -> float:
    """Cross-section of the trapezoid between the level-ice underside and the keel bottom
    z = -keel_height, m²: the part the rubble can fill (it cannot rise above the ice)."""
    z_top = level_ice_underside(ridge, water_density)
    height = ridge.keel_height + z_top
    if height <= 0.0:
        raise ValueError(f"ridge.keel_height: {ridge.keel_height:g} m must exceed the "
                         f"level-ice draft {-z_top:g} m")
    return (half_width_at(ridge, z_top) + 0.5 * ridge.keel_width) * height


def rubble_profile_volume(ridge, water_density: float) -> float:
    """:func:`rubble_profile_area` x length, m³ (voids included)."""
    return rubble_profile_area(ridge, water_density) * ridge.length


def solid_volume(ridge, water_density: float) -> float:
    """Ice volume in the keel, (1 - void_fraction) x rubble profile volume, m³."""
    return (1.0 - ridge.void_fraction) * rubble_profile_volume(ridge, water_density)


def half_width_at(ridge, z: float) -> float:
    """Half width of the keel profile at height z (z in [-keel_height, 0]), m."""
    s = min(max(-z / ridge.keel_height, 0.0), 1.0)
    return 0.5 * (ridge.width_waterline + s * (ridge.keel_width - ridge.width_waterline))


def level_ice_underside(ridge, water_density: float) -> float:
    """z of the freely floating level ice's underside, m."""
    return -ridge.ice_density / water_density * ridge.level_ice_thickness


# -- piece counts (scene: a dem_core.config.scene.Scene) ----------------------------------------------
def mean_piece_volume(scene, method: str = "auto") -> float:
    """Mean rubble-piece volume in m³.

    box: exact, L * W * T (the ± variations are symmetric and independent).
    polygon, method "sample": mean volume of 2000 pieces from ``dem_core.generate_rubble``
    (fixed seed, so the count is reproducible); method "analytic": E[width] * E[length] *
    thickness * 0.65 (beta means; 0.65 = measured area / AABB area, §3.4.2); "auto" samples
    when dem_core.rubble.shapes is importable, else analytic.
    """
    r = scene.ridge
    if r.rubble_shape == "box":
        return r.box_length * r.box_width * r.rubble_thickness
    if method not in ("auto", "sample", "analytic"):
        raise ValueError(f"method must be 'auto', 'sample' or 'analytic'; got {method!r}")
    if method in ("auto", "sample"):
        volume = _sampled_polygon_volume(r.rubble_thickness)
        if volume is not None:
            return volume
        if method == "sample":
            raise ValueError("method='sample' needs dem_core.generate_rubble (dem_core.rubble.shapes)")
    mean_width = RUBBLE_WIDTH_BETA[0] / sum(RUBBLE_WIDTH_BETA)
    mean_length = RUBBLE_LENGTH_BETA[0] / sum(RUBBLE_LENGTH_BETA)
    return POLYGON_AREA_FILL_MEASURED * mean_width * mean_length * r.rubble_thickness


def particle_count(scene, method: str = "auto") -> int:
    """Number of rubble pieces filling the keel: round((1 - void) x V / mean volume), V the
    trapezoid between the level-ice underside and z = -keel_height (the rubble cannot rise
    above the ice; the same profile the creation's porosity is measured on)."""
    solid = solid_volume(scene.ridge, scene.water.density)
    return max(1, int(round(solid / mean_piece_volume(scene, method))))


def estimated_piece_count(scene) -> float:
    """Pieces of the creation, as a float that may be huge (particle_count's rule without
    the rounding to int, so a nonsense scene is refused before anything is allocated)."""
    solid = solid_volume(scene.ridge, scene.water.density)
    return 1.5 * solid / mean_piece_volume(scene)


_SAMPLE_CACHE: dict[float, float] = {}


def _sampled_polygon_volume(thickness: float) -> float | None:
    if thickness in _SAMPLE_CACHE:
        return _SAMPLE_CACHE[thickness]
    try:
        from dem_core.rubble.shapes import generate_rubble
    except ImportError:
        return None
    pieces = generate_rubble(2000, thickness, shape="polygon", seed=20260101)
    import numpy as np
    volume = float(np.mean(np.asarray(pieces.volume, dtype=float)))
    _SAMPLE_CACHE[thickness] = volume
    return volume
