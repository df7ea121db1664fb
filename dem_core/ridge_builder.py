"""Ridge creation (source study §4.1): rubble placed on a grid, floated up against the level ice,
compacted by two auxiliary planes to the trapezoid keel profile; the result is a ridge file.

Procedure (every choice the source leaves open is marked "assumed"):

1. Rubble: the profile the rubble fills is the scene's trapezoid between the level-ice underside
   (z = -rho_i/rho_w h: the rubble cannot rise above the ice) and the keel bottom z =
   -keel_height (measured from the waterline, as the keel depth of the ridge file and the punch
   schedule). Its solid volume (1 - void) x that profile's volume
   (:meth:`dem_core.scene.RidgeParams.solid_volume`) is matched by the first pieces of one seeded
   :func:`dem_core.generate_rubble` draw whose total volume is nearest to it
   (:func:`creation_rubble`); :meth:`dem_core.scene.Scene.particle_count` is the expected count.
2. Grid placement (eq. 44, Fig. 32): d_max = the largest AABB diagonal of all pieces. Rows of
   cells along x within the ridge width at the waterline, then rows along y over the ridge length,
   then layers downward in z, the first layer just below the level-ice underside. Each piece's
   AABB centre sits on its cell centre, so every piece lies inside a sphere of diameter d_max
   about the cell centre; the cells are spread evenly over the ridge width and length (pitch =
   width / floor(width / cell) >= cell). ``orientation="random"``: uniformly random
   orientation, cells d_max in x, y and z (eq. 44 as written, no overlap in any orientation).
   ``orientation="aligned"`` (default, assumed): pieces flat as generated (thickness along z),
   cells d_max in x and y and the largest piece thickness in z (no overlap either, and a grid
   ~d_max/t times shallower, so the float-up takes seconds instead of minutes of simulated
   time). Cell sizes are multiplied by ``creation.grid_spacing_factor`` and by 1.001 (a gap: no
   contact at t = 0). Aligned pieces are moved by a random offset within their cell's free
   space in x and y (assumed: no aligned columns, which jam when compacted; still no overlap:
   the offset stays within the pitch minus the piece's extent). All pieces start submerged and
   at rest. Profile fill (default, assumed; ``fill="uniform"`` gives the source's even rows):
   each column of cells across the width takes a share of the pieces proportional to the
   profile's mean depth under it (from the level-ice underside to the keel bottom or the side
   line), filling layer after layer from the top while its share lasts, so the floated-up
   rubble is already about the trapezoid (deep in the middle, thin at the sides) and the
   planes shape it instead of having to drive it down. Why: with even rows the rubble floats
   up into a flat layer the full width wide, and the squeeze packs it densely instead of
   deepening it. The planes' normal force lifts the rubble by F_n (s - mu)/sqrt(1 + s^2) per
   sliding contact; that is zero for the test scenes' s = 1, but for Table 8's s = 1.58 even
   rows gave at full scale: punch_180 keel 0.257 m deep (target 0.375 m), porosity 0.453
   (0.55), bottom 0.74 m wide (0.313 m); punch_180_t50 0.244 m, 0.443, 0.84 m. A proxy (50 mm
   rubble, 1.0 m wide, 0.21 m keel width, 0.25 m deep, s = 1.58, seed 7): even rows 0.220 m
   deep, porosity 0.576, bottom 0.47 m; profile fill 0.252 m, 0.605, 0.30 m. Full scale,
   punch_180_t50 with the profile fill: 0.309 m (-18 %), porosity 0.475, bottom 0.445 m, width
   at the ice underside 1.401 m (1.443 m); the planes started 1.97 m apart instead of 2.30 m,
   and the friction still eased to 0.31 mu (crush hold at 128 checks, 9 stalls): the pack
   densifies while it is squeezed, the remaining gap to the profile. punch_small seeds 2 and
   7: 0.2475 / 0.227 m, porosity 0.548 / 0.49, bottom 0.295 / 0.24 m (even rows, docstring
   table below: 7-17 % short, bottom 0.39-0.51 m).
   Tried and dropped: auxiliary planes with mu_aux = max(mu, s) (no lift) under a rule that
   let them keep it while the rubble friction eased: even denser (punch_180_t50 porosity
   0.405, keel 0.234 m).
3. Planes during creation (a plane is the solid half-space n·x <= d, n pointing into the free
   region): the level-ice underside (n = -z, at z = -rho_i/rho_w h), end walls at y = 0 (n = +y)
   and y = ridge.length (n = -y), and two auxiliary planes with the keel's side slopes, normals
   (±1, 0, s)/|.|, s = (width_waterline - keel_width) / (2 keel_height), so their trace on the
   x-z plane is the trapezoid's side line. Their normal force on the rubble points inward and
   UP (the keel widens upward); their friction (the scene's mu) drags the rubble they slide
   along down the slope, since a plane moving inward moves down along its own surface relative
   to the rubble: with mu = 1 and s = 1 a sliding contact's force is purely horizontal.
   Creation-only (assumed): a keel floor, the half-space z <= -keel_height (n = +z, the scene's
   mu), active while the planes compact (step 5).
4. Phase "float-up": the auxiliary planes are inactive; the rubble rises under buoyancy against
   the level ice. It ends (assumed rule) when 95 % of the pieces move slower than half the
   plane speed (0.5 x creation.plane_speed), or after a cap of 4 x (grid depth / terminal rise
   speed estimate) + 1 s (assumed).
5. Phase "compaction": the auxiliary planes are activated just clear of the rubble (each placed
   so that the outermost rubble vertex lies a gap outside its solid side) and move inward,
   force-limited (assumed): each plane's speed is creation.plane_speed (horizontal speed of its
   waterline trace) times clip((1 - R/R_max) / 0.5, 0, 1), R the rubble's push along the plane
   normal and R_max = 2 (1 + mu) (rho_w - rho_i) g V_solid; a plane stops while any piece
   overlaps it by more than 20 % of its volume (exact clip). Crush hold (assumed): both planes
   stop while any piece's total overlap (with all pieces and planes: the quantity of the
   engine's guard, which stops the run at 50 % of the piece's volume) exceeds 60 % of the guard
   limit, and back off at 0.2 x plane_speed above 80 % of it. The speeds are updated every 25
   steps. The keel floor is placed at z = -keel_height (or just below the lowest rubble vertex,
   rising to -keel_height at plane_speed, held by the crush hold): the squeeze cannot extrude the
   keel's middle below the bottom, so the rubble fills the trapezoid's bottom corners instead.
   Creation-only device (assumed, measured to be needed): while the rubble holds both planes
   back (mean speed factor < 0.5), the friction coefficient of the rubble (pairs, level ice,
   end walls, floor; not the auxiliary planes) eases off, e-folding in 0.5 s, down to
   creation.friction_floor x mu (default 0.1; 1 switches the easing off), so the packing
   rearranges with as much friction as still lets the planes advance; it is never
   raised again during the compaction, and it is the scene's value from the reversal on (the
   final 2 s settle with the scene's friction); changed through
   :meth:`dem_core.simulation.Simulation.set_friction`.
   Why the Table 8 scenes switch it off (friction_floor = 1): the easing lets the squeezed pack
   densify instead of deepening. With the profile fill, no easing / eased:
   punch_180 (3105 pieces) keel 0.3545 m (-5.5 %) / 0.3075 m (-18 %), porosity 0.564 / 0.487,
   width at the ice underside 1.493 / 1.426 m (1.443 m), bottom 0.431 / 0.472 m (0.313 m),
   187 695 / 195 591 steps, the planes stalling 1.568 m apart (reversal on a stall, 23.7 s);
   punch_180_t50 (1237 pieces) 0.338 m (-10 %) / 0.309 m, porosity 0.5535 / 0.475, width
   1.52 / 1.401 m, bottom 0.456 / 0.445 m, 123 766 / 138 978 steps, stalling 1.658 m apart.
   A stall here is the crush hold (largest plane reaction 102-166 N of the 1110 N limit): some
   piece stays squeezed, and without the easing nothing lets it slip. The tiny test scene needs
   the easing to reach the width (without it all three seeds stall, though within 10 % in depth
   and porosity), hence the default 0.1.
   Measured history on punch_small (seed 7, 178-piece draw): the former stop/jam rule with
   frictional planes and a 10 % overlap hold reversed on a jam at 1.07 m (keel 0.21 m deep);
   frictionless planes with friction ramped 0.1 -> 1 x mu stalled at 0.97 m (0.17 m); a fixed
   0.1 mu reached the width but densified the packing to porosity ~0.42 (0.16 m).
   Why the crush hold: punch_small seed 2 (R_max with factor 4, no crush hold) stopped with a
   deep-overlap SimulationError at t = 10.35 s, 0.02 m before the width, both planes at full
   speed (push 48 / 66 N of the 131 N limit): a small piece (7.7e-6 m^3, a twelfth of the mean)
   standing on edge between the end wall y = 0 and a large piece lying flat against that wall,
   its overlap (wall 0.29 + that piece 0.21 of its volume) growing steadily for 1.5 s. The
   20 % rule watched the auxiliary planes only, and a small piece's overlap fraction under a
   given force is largest (F = Y V/Lc, Lc ~ V^(1/3): the fraction grows as V^(-2/3)).
   Why factor 2 and the floor (tiny test scene of tests/test_ridge_builder.py): with factor 4
   and no floor (seeds 1-5, the former depth estimator below) the keel read -2..+17 %: the
   squeeze extruded the middle below the bottom (a rounded V). After the reversal the pack
   rebounds downward (seed 3, factor 4, with the floor: 1 cm within 0.4 s; the level ice
   carried 9.5 N at the reversal against the pack's 1.7 N net buoyancy, 2.9 N 2 s later). The
   floor holds the bottom until the reversal and the halved limit halves the stored push
   (largest plane push 5.5-6.5 N instead of 7.4-12.6 N): seeds 1-10, P95 keel depth
   -3..+7 %, porosity -12..+6 % (seed 6 -12 %, the others within +-7 %); factor 4 with the floor
   gave -8..+10 % and -8..+10 %. On punch_small the rubble stays above the floor (it packs
   denser than the void fraction rather than extruding: porosity 0.50-0.52 at the reversal) and
   the crush hold acts in seeds 1 and 4 (and at one check in seed 3).
6. When their distance at the waterline equals ridge.width_waterline, they reverse (move
   outward at creation.plane_speed; §4.1, Fig. 34) and the floor moves down at plane_speed.
   Fallback (assumed): both planes stalled (speed factor < 0.05) for 1 s also reverse them
   (``reversal_cause`` = "width" or "stall"). The run ends creation.reversal_duration (2 s)
   after the reversal, or at creation.max_time (then ``terminated_by = "max_time"``). The
   profile at the reversal is recorded too (``profile_at_reversal``).

Achieved profile (:func:`ridge_profile_statistics`; measured on the final state):

- keel depth: P95, the 95th percentile of the depth of each piece's lowest vertex over the
  pieces whose centroid lies in the central strip |x - center_x| <= max(keel_width, d_max)/2
  (robust to single stray pieces; ``keel_depth_p95`` is the same number). A packing against a
  flat bottom has its bottom layer's lowest vertices at the bottom (about 1/layers of the
  strip's pieces, > 5 % for fewer than 20 layers), so P95 is the bottom there. The former
  extrapolation z_u + (P95 - z_u) / 0.95 (lowest vertices spread uniformly from the ice to the
  bottom) read 3-7 % deeper than the keel floor at z = -0.12 m that held the rubble at the
  reversal (tiny test scene). Also recorded, ``keel_depth_columns``: that strip cut into
  columns along y as wide as the mean piece bounding diameter, the median of the columns'
  deepest vertex depths (the rough bottom surface's median; biased deep by about a piece's
  tilt), and ``max_depth``.
- widths: (P97.5 - P2.5) / 0.95 of the vertex x (the full extent of a uniform band, robust to
  strays) in a band one rubble thickness t deep under the level-ice underside
  (``width_top_band``) and above the measured keel bottom (``width_bottom_band``). A band of a
  trapezoid spans the widths W(z_lo)..W(z_hi), so these are the widths at the band middles
  (for punch_small's target profile 0.744 and 0.32 m, not 0.764 and 0.30 m). The achieved
  trapezoid is the straight side line through the two (``side_slope``, half-width per unit
  height) read at the ice underside (``width_ice_underside``, compared with the profile's
  width there, ``target_width_ice_underside``; the rubble cannot rise above the ice, so not
  with width_waterline at z = 0) and at the keel bottom (``keel_width``).
- porosity: 1 - (total rubble volume) / (achieved profile volume), the achieved profile being
  that trapezoid from the level-ice underside to the keel bottom, times the ridge length (the
  same volume as with the band-middle widths: the side line is straight).

Measured (this procedure with the former even rows, fill="uniform", before the profile fill; 1
numba thread on a shared 2-core machine; depth = P95, in brackets the column median; widths at the
ice underside / keel bottom; the runs are chaotic, so any change of the engine's floating-point
order reshuffles the individual numbers):

=================  =====  ===============  =========  ===========  =====  ========  ======
scene, seed        n      keel depth m     porosity   widths m     t_rev  reversal  wall s
=================  =====  ===============  =========  ===========  =====  ========  ======
punch_small 1      188    0.230 (0.249)    0.546      0.772 0.385  11.9   width     93
punch_small 2      189    0.209 (0.227)    0.548      0.776 0.512  11.3   width     91
punch_small 3      172    0.233 (0.259)    0.564      0.791 0.393  11.2   width     75
punch_small 4      172    0.215 (0.251)    0.554      0.800 0.460  11.8   width     80
punch_small 7      194    0.218 (0.254)    0.563      0.778 0.491  13.2   width     95
tiny 1             89     0.126 (0.131)    0.524      0.335 0.081  4.5    width     14
tiny 2             88     0.118 (0.120)    0.549      0.325 0.141  6.7    width     16
tiny 3             89     0.122 (0.124)    0.537      0.338 0.106  7.0    width     15
=================  =====  ===============  =========  ===========  =====  ========  ======

Targets: punch_small 0.25 m, 0.55, 0.764 m at the ice underside, 0.30 m; tiny 0.12 m, 0.55,
0.342 m, 0.12 m. punch_small's keel stays 7-17 % short of the depth (P95; -9..+4 % by the
column median): at the reversal it is 0.211-0.234 m deep at porosity 0.50-0.52, and the keel
bottom there is as wide as the planes' trapezoid at that depth (0.32-0.40 m), i.e. the rubble
fills the planes' profile down to where it packs, not to the bottom. In the 2 s after the
reversal the lower sides follow the retreating planes outward (keel width +0.05..+0.12 m,
the side slope steepens from 1 to 0.7-0.9) while the depth changes by < 0.006 m; that widening
is the release of the compacted pack (the source's reversal), not a measuring artefact (the
former band reading added s t = 0.02 m more). At the reversal of the tiny scene (floor at
0.12 m) P95 read 0.118-0.123 m, the deepest vertex 0.121-0.124 m, and the former
extrapolation 0.124-0.129 m: deeper than any vertex.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from .assembly import add_static_planes, cohesion_modulus, dem_effects, simulation_parameters
from .overlap import halfspace_clip_kernel
from .ridgefile import save_ridge
from .scene import Scene
from .world import World, WorldBuilder, quaternion_to_matrix

__all__ = ["RidgeBuild", "build_ridge", "grid_placement", "ridge_arrays",
           "ridge_profile_statistics", "simulation_parameters", "save_built_ridge",
           "ORIENTATIONS"]

ORIENTATIONS = ("aligned", "random")
_GRID_GAP = 1.001            # cell size factor: pieces start apart, never touching
_PLANE_GAP_FRACTION = 0.05   # auxiliary planes start this fraction of d_max clear of the rubble
_CHECK_STEPS = 200           # steps between phase checks
_COMPACTION_CHECK_STEPS = 25  # steps between plane-speed updates while compacting
_HOLD_OVERLAP_FRACTION = 0.20  # a plane stops while a piece overlaps it by more (assumed)
_CRUSH_HOLD = 0.6            # both planes stop while a piece's total overlap (all its contacts)
                             # exceeds this fraction of the engine's guard limit (assumed)
_CRUSH_RETREAT = 0.8         # ... and back off above this fraction (assumed)
_RETREAT_SPEED_FACTOR = 0.2  # backing-off speed / plane_speed
_FORCE_LIMIT_FACTOR = 2.0    # plane force limit in units of (1 + mu) x net rubble buoyancy
_SLOWDOWN_START = 0.5        # planes slow down above this fraction of the force limit
_STALL_SPEED_FACTOR = 0.05   # both planes slower than this fraction of plane_speed = stalled
_STALL_TIME = 1.0            # s: planes stalled this long reverse (assumed fallback)
_AUX_PLANE_FRICTION = 1.0    # auxiliary-plane friction / the scene's mu
_FRICTION_EASE_TIME = 0.5    # s: e-folding time of the friction while the planes are held
_PROFILE_KEYS = ("keel_depth", "width_ice_underside", "keel_width", "porosity",
                 "width_top_band", "width_bottom_band", "keel_depth_columns", "max_depth")


def _random_quaternions(rng, n):
    """Uniformly distributed unit quaternions (w, x, y, z) (Shoemake)."""
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    q = np.column_stack([b * np.cos(2 * np.pi * u3), a * np.sin(2 * np.pi * u2),
                         a * np.cos(2 * np.pi * u2), b * np.sin(2 * np.pi * u3)])
    return q / np.linalg.norm(q, axis=1)[:, None]


def grid_placement(rubble, scene: Scene, *, orientation: str = "aligned", seed: int | None = None,
                   fill: str = "profile"):
    """Centroid positions (n,3) m and orientations (n,4) on the eq. 44 grid (module docstring).

    fill: "profile" (default) gives each column of cells across the width a share of the
    pieces proportional to the keel profile's depth under it; "uniform" fills every column to
    the same depth (the source's rows, Fig. 32).
    Returns (positions, quaternions, info) with info = dict(d_max, cell (3,), per_row, rows,
    layers, grid_depth, column_quota) in m (quota: pieces per column).
    """
    if orientation not in ORIENTATIONS:
        raise ValueError(f"orientation: must be one of {', '.join(ORIENTATIONS)}, got "
                         f"{orientation!r}")
    if fill not in ("profile", "uniform"):
        raise ValueError(f"fill: must be 'profile' or 'uniform', got {fill!r}")
    r = scene.ridge
    n = len(rubble.volume)
    vo = rubble.vert_offset
    v = rubble.flat_vertices
    lo = np.minimum.reduceat(v, vo[:-1], axis=0)
    hi = np.maximum.reduceat(v, vo[:-1], axis=0)
    extent = hi - lo
    box_centre = 0.5 * (lo + hi)                     # AABB centre in the body frame
    d_max = float(np.max(np.linalg.norm(extent, axis=1)))   # eq. 44
    factor = scene.creation.grid_spacing_factor * _GRID_GAP
    if orientation == "random":
        cell = np.full(3, d_max * factor)
    else:
        cell = np.array([d_max, d_max, float(np.max(extent[:, 2]))]) * factor
    per_row = max(1, int(math.floor(r.width_waterline / cell[0])))
    rows = max(1, int(math.floor(r.length / cell[1])))
    if rows * cell[1] > r.length + 1e-12:
        raise ValueError(f"ridge.length: {r.length:g} m is shorter than one grid cell "
                         f"({cell[1]:.4g} m = d_max of the rubble); make the ridge longer")
    # the cells' pitch stretches the rows over the full ridge width and length (pitch >= cell):
    # the floated-up rubble then spans the waterline width the planes compact it to
    pitch = np.array([r.width_waterline / per_row, r.length / rows, cell[2]])
    column_x = r.center_x + (np.arange(per_row) - 0.5 * (per_row - 1)) * pitch[0]
    z_top = r.level_ice_underside(scene.water.density)
    if fill == "profile":
        quota = _column_quota(n, _profile_depth_over(r, z_top, column_x, pitch[0]))
    else:
        quota = np.full(per_row, n)          # no limit: the rows of Fig. 32, layer by layer
    ix, iy, iz = _fill_cells(n, rows, quota)
    layers = int(iz.max()) + 1 if n else 0
    x = column_x[ix]
    y = 0.5 * r.length + (iy - 0.5 * (rows - 1)) * pitch[1]
    z = z_top - (iz + 0.5) * cell[2]
    centres = np.column_stack([x, y, z])
    rng = np.random.default_rng(np.random.SeedSequence(scene.seed if seed is None
                                                       else seed).spawn(1)[0])
    if orientation == "random":
        quats = _random_quaternions(rng, n)
    else:
        quats = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        # jitter each flat piece within its cell's free space (x, y), so the pieces do not rise
        # in aligned columns (which jam when compacted); never outside the cell: no overlap
        free = np.maximum(pitch[None, :2] - extent[:, :2], 0.0)
        centres[:, :2] += (rng.random((n, 2)) - 0.5) * free
    rot = quaternion_to_matrix(quats)
    positions = centres - np.einsum("nij,nj->ni", rot, box_centre)
    info = dict(d_max=d_max, cell=cell.tolist(), pitch=pitch.tolist(), per_row=per_row,
                rows=rows, layers=layers, grid_depth=float(layers * cell[2]),
                column_quota=np.bincount(ix, minlength=per_row).tolist())
    return positions, quats, info


def _profile_depth_over(ridge, z_top, column_x, width):
    """Mean depth (m) of the keel profile below z_top over each column [x - w/2, x + w/2]:
    down to the keel bottom within the keel width, to the side line outside it."""
    offsets = (np.arange(64) + 0.5) / 64 - 0.5                 # midpoint rule, 64 points
    xs = column_x[:, None] + offsets[None, :] * width
    s = _side_slope(ridge)
    half_gap = np.maximum(np.abs(xs - ridge.center_x) - 0.5 * ridge.keel_width, 0.0)
    z_bottom = -ridge.keel_height + half_gap / s
    return np.maximum(z_top - z_bottom, 0.0).mean(axis=1)


def _column_quota(n, depth):
    """Pieces per column, proportional to depth (largest remainders; sum n)."""
    share = depth / depth.sum() * n
    quota = np.floor(share).astype(np.int64)
    for i in np.argsort(-(share - quota), kind="stable")[: n - int(quota.sum())]:
        quota[i] += 1
    return quota


def _fill_cells(n, rows, quota):
    """(column, row, layer) of pieces 0..n-1: layer after layer from the top, row after row
    along y, column after column along x, each column taking its quota of pieces."""
    cells = []
    layer = 0
    while len(cells) < n:
        for j in range(rows):
            for i in range(quota.size):
                if layer * rows + j < quota[i]:
                    cells.append((i, j, layer))
        layer += 1
    c = np.array(cells[:n], dtype=np.int64).reshape(-1, 3)
    return c[:, 0], c[:, 1], c[:, 2]


def _side_slope(ridge) -> float:
    """s: the keel's half-width increase per unit height (-), the side lines' slope."""
    return (ridge.width_waterline - ridge.keel_width) / (2.0 * ridge.keel_height)


def _side_normals(scene: Scene):
    s = _side_slope(scene.ridge)
    norm = math.hypot(1.0, s)
    return np.array([1.0, 0.0, s]) / norm, np.array([-1.0, 0.0, s]) / norm


@dataclass
class RidgeBuild:
    """Outcome of :func:`build_ridge`: the live ``world`` / ``sim`` and the figures."""

    world: World
    sim: object
    stats: dict
    metadata: dict
    arrays: dict = field(default_factory=dict)


def build_ridge(scene: Scene, *, seed: int | None = None, orientation: str = "aligned",
                max_time: float | None = None, progress=None, vtk_series=None,
                vtk_every: int = 0, n_particles: int | None = None, log=None,
                checkpoint=None, checkpoint_interval: float = 600.0,
                allow_large: bool = False) -> RidgeBuild:
    """Run the ridge creation of ``scene`` (module docstring); returns a :class:`RidgeBuild`.

    seed: overrides scene.seed (rubble shapes and random orientations). max_time s: overrides
    creation.max_time. progress: a :class:`ridge_cli.progress.SimulationProgress` (or None).
    vtk_series: a :class:`dem_core.vtk.VtkSeries` written every ``vtk_every`` steps (0 = never).
    n_particles: override of the particle count (tests); None = scene.particle_count().
    log: optional callable(str) told about each phase change.
    checkpoint: path of a checkpoint file (:mod:`dem_core.checkpoint`): if it exists the
    creation continues from it (bit for bit the same run; CheckpointError if it belongs to other
    inputs); the state is saved there every ``checkpoint_interval`` s of wall time. The caller
    removes it once the ridge file is written.
    allow_large: lift the limits of :mod:`dem_core.limits` (pieces, steps, memory), which
    otherwise refuse a creation that cannot finish or fit (RunLimitError, before allocating).
    Inside :func:`dem_core.limits.deferred_interrupt`, Ctrl-C stops the creation at the next
    check (every few steps) with :class:`dem_core.limits.RunInterrupted`, after saving the
    checkpoint when one is asked for. Non-finite profile statistics raise SimulationError.
    """
    from .errors import SimulationError
    from .limits import RunInterrupted, check_pieces, check_steps, interrupt_requested
    from .overlap import make_overlap_scratch
    from .simulation import Simulation

    wall_start = _time.perf_counter()
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    seed = scene.seed if seed is None else seed
    c = scene.creation
    r = scene.ridge
    max_time = c.max_time if max_time is None else float(max_time)
    if not (math.isfinite(max_time) and max_time > 0):
        raise ValueError(f"max_time: must be > 0 s, got {max_time!r}")
    if n_particles is not None and int(n_particles) < 1:
        raise ValueError(f"n_particles: must be >= 1, got {n_particles}")
    if n_particles is not None:
        check_pieces(n_particles, "n_particles", allow_large=allow_large)
    else:
        check_pieces(_estimated_piece_count(scene), "ridge: the keel profile and void fraction",
                     allow_large=allow_large)
    rubble = creation_rubble(scene, seed, n_particles)
    n = len(rubble.volume)
    positions, quats, grid = grid_placement(rubble, scene, orientation=orientation, seed=seed)

    builder = WorldBuilder()
    builder.add_rubble(rubble, positions, density=r.ice_density, young_modulus=r.young_modulus,
                       friction=r.friction_coefficient, orientations=quats)
    planes = add_static_planes(builder, scene, level_ice=True)
    n_left, n_right = _side_normals(scene)
    # placeholders; placed and activated when the float-up is over (friction: docstring, 3.)
    planes["aux_left"] = builder.add_plane(n_left, (r.center_x - 10 * r.width_waterline, 0, 0),
                                           young_modulus=r.young_modulus,
                                           friction=_AUX_PLANE_FRICTION * r.friction_coefficient,
                                           active=False)
    planes["aux_right"] = builder.add_plane(n_right, (r.center_x + 10 * r.width_waterline, 0, 0),
                                            young_modulus=r.young_modulus,
                                            friction=_AUX_PLANE_FRICTION * r.friction_coefficient,
                                           active=False)
    # keel floor (creation-only, assumed): the solid half-space below the keel bottom while the
    # planes compact (docstring, 5.)
    planes["keel_floor"] = builder.add_plane((0, 0, 1), (r.center_x, 0, -r.keel_height),
                                             young_modulus=r.young_modulus,
                                             friction=r.friction_coefficient, active=False)
    world = builder.build()
    sim = Simulation(world, simulation_parameters(scene), effects=dem_effects(scene))
    dt = sim.dt
    check_steps(max_time, dt, "creation.max_time", allow_large=allow_large)
    warn_sliver(sim, log)
    left, right, floor = planes["aux_left"], planes["aux_right"], planes["keel_floor"]
    floor_rising = False
    clip_scratch = make_overlap_scratch(world.geometry)[0]
    overlap_scratch = np.zeros(world.n_bodies)
    guard_limit = sim.params.max_overlap_fraction
    # the scene's friction coefficients; the creation lowers them during the compaction only
    body_friction = world.friction.copy()
    plane_friction = world.plane_friction.copy()

    # float-up cap from the terminal rise speed of a flat piece rising face first, with the
    # engine's drag area = surface / 4 ~ face area / 2: Δρ g t A = ½ ρ_w C_d (A/2) v² (assumed)
    rho_w = scene.water.density
    c_d = max(r.viscous_damping_coefficient, 1e-3)
    thickness = r.rubble_thickness
    rise_speed = math.sqrt(2.0 * (rho_w - r.ice_density) * scene.scene.gravity * thickness
                           / (rho_w * c_d * 0.5))
    float_cap = min(max_time, 4.0 * grid["grid_depth"] / rise_speed + 1.0)

    # plane force limit, N (module docstring, step 5)
    force_limit = _plane_force_limit(scene, float(np.sum(rubble.volume)))
    speed_factor = np.ones(2)
    t_stalled = None
    stall_count = 0
    max_reaction = 0.0
    max_total_overlap = 0.0
    crush_hold_count = 0
    reversal_cause = None
    phase = "float_up"
    t_float_end = t_reverse = None
    start_distance = None
    min_friction_fraction = 1.0
    profile_at_reversal = None
    terminated_by = "max_time"
    last_vtk = -1
    friction_fraction = 1.0
    t_check = 0.0
    wall_before = 0.0

    # checkpoint: the engine state, the friction the creation set, and the loop's own state
    def nan_if_none(x):
        return np.float64(np.nan if x is None else x)

    def none_if_nan(x):
        x = float(x)
        return None if math.isnan(x) else x

    def save_checkpoint_now():
        import json
        from .checkpoint import save_checkpoint
        run = dict(phase=np.array(phase), speed_factor=speed_factor,
                   t_stalled=nan_if_none(t_stalled), stall_count=np.int64(stall_count),
                   max_reaction=np.float64(max_reaction),
                   max_total_overlap=np.float64(max_total_overlap),
                   crush_hold_count=np.int64(crush_hold_count),
                   reversal_cause=np.array(reversal_cause or ""),
                   t_float_end=nan_if_none(t_float_end), t_reverse=nan_if_none(t_reverse),
                   start_distance=nan_if_none(start_distance),
                   min_friction_fraction=np.float64(min_friction_fraction),
                   profile_at_reversal=np.array(json.dumps(_json_clean(profile_at_reversal))),
                   last_vtk=np.int64(last_vtk), floor_rising=np.bool_(floor_rising),
                   friction_fraction=np.float64(friction_fraction),
                   t_check=np.float64(t_check), body_friction=world.friction.copy(),
                   plane_friction=world.plane_friction.copy(),
                   wall_time=np.float64(wall_before + _time.perf_counter() - wall_start))
        save_checkpoint(checkpoint, "ridge build", checkpoint_key, sim.save_state(), run)

    resumed = False
    if checkpoint is not None:
        import json
        from pathlib import Path

        from .checkpoint import fingerprint, load_checkpoint
        checkpoint_key = fingerprint("ridge build", scene, seed, orientation, max_time,
                                     n_particles)
        if Path(checkpoint).exists():
            state, run = load_checkpoint(checkpoint, "ridge build", checkpoint_key)
            sim.restore_state(state)
            sim.set_friction(body_friction=run["body_friction"],
                             plane_friction=run["plane_friction"])
            phase = str(run["phase"])
            speed_factor = np.array(run["speed_factor"], dtype=float)
            t_stalled = none_if_nan(run["t_stalled"])
            stall_count = int(run["stall_count"])
            max_reaction = float(run["max_reaction"])
            max_total_overlap = float(run["max_total_overlap"])
            crush_hold_count = int(run["crush_hold_count"])
            reversal_cause = str(run["reversal_cause"]) or None
            t_float_end = none_if_nan(run["t_float_end"])
            t_reverse = none_if_nan(run["t_reverse"])
            start_distance = none_if_nan(run["start_distance"])
            min_friction_fraction = float(run["min_friction_fraction"])
            profile_at_reversal = json.loads(str(run["profile_at_reversal"]))
            last_vtk = int(run["last_vtk"])
            floor_rising = bool(run["floor_rising"])
            friction_fraction = float(run["friction_fraction"])
            t_check = float(run["t_check"])
            wall_before = float(run["wall_time"])
            resumed = True
            if progress is not None and hasattr(progress, "continued_from"):
                progress.continued_from(sim.time, sim.step_count)
            if log:
                log(f"t = {sim.time:.3f} s: continuing from checkpoint {checkpoint} "
                    f"(phase {phase})")
    last_save = _time.perf_counter()
    closing_seen = None     # (t, distance) of this process's first compaction check (progress)

    def write_vtk():
        if vtk_series is None:
            return
        g = world.geometry
        vtk_series.write_frame(sim.time, particles=dict(
            vertices=g.vertices, vert_offset=g.vert_offset, triangles=g.triangles,
            tri_offset=g.tri_offset, position=world.position, quaternion=world.quaternion,
            velocity=world.velocity))

    def waterline_distance():
        xl = world.plane_offset[left] / world.plane_normal[left, 0]
        xr = world.plane_offset[right] / world.plane_normal[right, 0]
        return xr - xl

    def set_friction(fraction):
        planes_mu = plane_friction * fraction
        # the auxiliary planes keep their friction: sliding along a plane moving inward drags
        # the rubble down its slope, so the plane pushes inward instead of inward and up
        planes_mu[[left, right]] = plane_friction[[left, right]]
        # effective from the next step (Simulation.set_friction); with the scene's "friction"
        # effect off the engine stays frictionless
        sim.set_friction(body_friction=body_friction * fraction, plane_friction=planes_mu)

    def set_plane_speeds(factors, direction=1.0):
        sim.set_plane(left, velocity=(direction * factors[0] * c.plane_speed, 0.0, 0.0))
        sim.set_plane(right, velocity=(-direction * factors[1] * c.plane_speed, 0.0, 0.0))

    if not resumed:
        write_vtk()
    while sim.time < max_time - 0.5 * dt:
        n_steps = min(_CHECK_STEPS, max(1, int(round((max_time - sim.time) / dt))))
        if phase == "compaction":
            # step exactly to the reversal point (the distance closes at most at 2 plane_speed)
            remaining = (waterline_distance() - r.width_waterline) / (
                max(float(np.sum(speed_factor)), 0.0) * c.plane_speed * dt + 1e-300)
            n_steps = min(n_steps, _COMPACTION_CHECK_STEPS,
                          max(1, int(math.ceil(remaining - 1e-9))))
        elif phase == "reversed":
            left_steps = int(round((t_reverse + c.reversal_duration - sim.time) / dt))
            n_steps = min(n_steps, max(1, left_steps))
        if vtk_series is not None and vtk_every > 0:
            n_steps = min(n_steps, vtk_every - sim.step_count % vtk_every)
        sim.step(n_steps)
        if vtk_series is not None and vtk_every > 0 and sim.step_count % vtk_every == 0 \
                and sim.step_count != last_vtk:
            write_vtk()
            last_vtk = sim.step_count
        if progress is not None:
            progress.update(sim.time, sim.step_count)
        if phase == "float_up":
            # 95th percentile: a few pieces rattling at the surface do not hold up the run
            v_max = float(np.percentile(np.linalg.norm(world.velocity, axis=1), 95.0))
            settled = v_max < 0.5 * c.plane_speed and sim.time > 10 * _CHECK_STEPS * dt
            if settled or sim.time >= float_cap:
                _activate_aux_planes(sim, world, scene, left, right, grid["d_max"])
                # the floor starts clear of the rubble and rises to the keel bottom if needed
                z_low = float(np.min(_world_vertices(world)[:, 2]))
                sim.set_plane(floor, offset=min(-r.keel_height,
                                                z_low - _PLANE_GAP_FRACTION * grid["d_max"]),
                              active=True)
                floor_rising = bool(world.plane_offset[floor] < -r.keel_height)
                if floor_rising:
                    sim.set_plane(floor, velocity=(0.0, 0.0, c.plane_speed))
                phase, t_float_end = "compaction", sim.time
                start_distance = waterline_distance()
                friction_fraction = 1.0
                t_check = sim.time
                if log:
                    log(f"t = {sim.time:.3f} s: float-up over (95 % of speeds < {v_max:.3g} m/s); "
                        f"auxiliary planes {start_distance:.3f} m apart at the waterline")
        elif phase == "compaction":
            # force-limited plane motion: each plane slows down smoothly as the rubble's push
            # on it approaches the limit, and stops while a piece is crushed into it
            check_time = sim.time - t_check
            t_check = sim.time
            reaction = -np.einsum("ij,ij->i", sim.plane_reactions()[[left, right]],
                                  world.plane_normal[[left, right]])
            max_reaction = max(max_reaction, float(reaction.max()))
            crushed = np.array([_plane_overlap_fraction(sim, world, q, clip_scratch)
                                for q in (left, right)])
            new_factor = np.clip((1.0 - reaction / force_limit) / (1.0 - _SLOWDOWN_START),
                                 0.0, 1.0)
            # in steps of 1/20: set_plane makes the engine re-evaluate the forces at the same
            # state (one force evaluation more), so only on a real change
            new_factor = np.round(new_factor * 20.0) / 20.0
            new_factor[crushed > _HOLD_OVERLAP_FRACTION] = 0.0
            # a piece crushed anywhere (between pieces, against the level ice or an end wall,
            # e.g. a small piece pinned by a large one) holds both planes, and near the guard
            # limit they back off, so the packing relaxes instead of the run stopping
            worst = float(np.max(_total_overlap_fractions(sim, world, clip_scratch,
                                                          overlap_scratch)))
            max_total_overlap = max(max_total_overlap, worst)
            crush_held = worst > _CRUSH_HOLD * guard_limit
            if crush_held:
                crush_hold_count += 1
                new_factor[:] = (-_RETREAT_SPEED_FACTOR if worst > _CRUSH_RETREAT * guard_limit
                                 else 0.0)
            if not np.array_equal(new_factor, speed_factor):
                speed_factor = new_factor
                set_plane_speeds(speed_factor)
            if floor_rising and world.plane_offset[floor] >= -r.keel_height:
                sim.set_plane(floor, offset=-r.keel_height, velocity=(0.0, 0.0, 0.0))
                floor_rising = False
            elif floor_rising and crush_held != bool(world.plane_velocity[floor, 2] == 0.0):
                sim.set_plane(floor, velocity=(0.0, 0.0, 0.0 if crush_held else c.plane_speed))
            distance = waterline_distance()
            # friction eases off only while the rubble holds both planes back (creation-only
            # device), so the packing keeps as much of its friction as still lets the planes
            # advance; it is the scene value again from the reversal on
            if np.mean(speed_factor) < 0.5:
                friction_fraction = max(c.friction_floor, friction_fraction
                                        * math.exp(-check_time / _FRICTION_EASE_TIME))
                set_friction(friction_fraction)
                min_friction_fraction = min(min_friction_fraction, friction_fraction)
            if np.all(speed_factor < _STALL_SPEED_FACTOR):
                if t_stalled is None:
                    t_stalled = sim.time
                    stall_count += 1
            else:
                t_stalled = None
            at_width = distance <= r.width_waterline + 1e-9
            stalled = t_stalled is not None and sim.time - t_stalled >= _STALL_TIME
            if at_width or stalled:
                reversal_cause = "width" if at_width else "stall"
                set_friction(1.0)
                speed_factor = np.ones(2)
                set_plane_speeds(speed_factor, direction=-1.0)
                sim.set_plane(floor, velocity=(0.0, 0.0, -c.plane_speed))   # moves away too
                phase, t_reverse = "reversed", sim.time
                profile_at_reversal = ridge_profile_statistics(world, scene, d_max=grid["d_max"])
                if log:
                    log(f"t = {sim.time:.3f} s: planes reversing ({reversal_cause}: "
                        f"{distance:.3f} m apart at the waterline; largest plane reaction "
                        f"{max_reaction:.3g} N of limit {force_limit:.3g} N)")
        elif phase == "reversed":
            if sim.time >= t_reverse + c.reversal_duration - 0.5 * dt:
                terminated_by = "reversal"
                break
        if progress is not None and hasattr(progress, "expect_end"):
            closing_seen = _report_expected_end(progress, phase, sim.time, t_reverse,
                                                c.reversal_duration, waterline_distance(),
                                                r.width_waterline, 2.0 * c.plane_speed,
                                                closing_seen, t_stalled)
        if checkpoint is not None and _time.perf_counter() - last_save >= checkpoint_interval:
            save_checkpoint_now()
            last_save = _time.perf_counter()
        if interrupt_requested():
            if checkpoint is not None:
                save_checkpoint_now()
            raise RunInterrupted(sim.time, checkpoint)
    if checkpoint is not None and terminated_by == "max_time":
        save_checkpoint_now()   # a short creation: a rerun accepting it finishes at once
    set_friction(1.0)
    if vtk_series is not None and last_vtk != sim.step_count:
        write_vtk()

    stats = ridge_profile_statistics(world, scene, d_max=grid["d_max"])
    for key in _PROFILE_KEYS:
        if not math.isfinite(stats[key]):
            raise SimulationError(-1, sim.time, "non-finite ridge statistics",
                                  f"{key} = {stats[key]} after the creation: the rubble "
                                  "left the profile (check the scene's magnitudes)")
    stats.update(
        n_particles=n, seed=seed, orientation=orientation, d_max=grid["d_max"],
        grid_cell=grid["cell"], grid_per_row=grid["per_row"], grid_rows=grid["rows"],
        grid_layers=grid["layers"], grid_depth=grid["grid_depth"], dt=dt,
        simulated_time=sim.time, steps=sim.step_count, float_up_end_time=t_float_end,
        reversal_time=t_reverse, terminated_by=terminated_by, plane_stall_count=stall_count,
        reversal_cause=reversal_cause,
        plane_force_limit=force_limit, max_plane_reaction=max_reaction,
        max_compaction_overlap_fraction=max_total_overlap, crush_hold_checks=crush_hold_count,
        min_compaction_friction=min_friction_fraction * r.friction_coefficient,
        profile_at_reversal=({k: profile_at_reversal[k] for k in _PROFILE_KEYS}
                             if profile_at_reversal is not None else None),
        final_plane_distance_waterline=(waterline_distance() if t_float_end is not None
                                        else None),
        wall_time=wall_before + _time.perf_counter() - wall_start,
        target_keel_depth=r.keel_height, target_width_waterline=r.width_waterline,
        target_width_ice_underside=2.0 * r.half_width_at(r.level_ice_underside(rho_w)),
        target_keel_width=r.keel_width, target_porosity=r.void_fraction)
    metadata = dict(scene=scene.name, seed=int(seed), creation=_json_clean(stats),
                    scene_settings=_json_clean(scene.to_dict()))
    result = RidgeBuild(world=world, sim=sim, stats=stats, metadata=metadata)
    result.arrays = ridge_arrays(world, sim, rubble)
    return result


def _report_expected_end(progress, phase, time, t_reverse, reversal_duration, distance, width,
                         full_closing_speed, closing_seen, t_stalled=None):
    """Tell the progress bar when the creation should end: the reversal_duration after the
    planes reach the width, at the closing speed (m/s) seen so far in this process (the nominal
    full speed until there is one, a bound: held planes close slower); while both planes are
    stalled (since t_stalled s) no later than the stall reversal, _STALL_TIME after the stall
    began; unknown while floating up. Returns the updated closing_seen reference (t s, m)."""
    if phase == "reversed":
        progress.expect_end(t_reverse + reversal_duration)
    elif phase == "compaction":
        if closing_seen is None:
            closing_seen = (time, distance)
        elapsed = time - closing_seen[0]
        speed = (closing_seen[1] - distance) / elapsed if elapsed > 0 else 0.0
        if not speed > 0.0:
            speed = full_closing_speed
        end = time + max(distance - width, 0.0) / speed + reversal_duration
        if t_stalled is not None:
            end = min(end, t_stalled + _STALL_TIME + reversal_duration)
        progress.expect_end(end)
    return closing_seen


def _estimated_piece_count(scene: Scene) -> float:
    """Pieces of the creation, as a float that may be huge (scene.particle_count's rule without
    the rounding to int, so a nonsense scene is refused before anything is allocated)."""
    solid = scene.ridge.solid_volume(scene.water.density)
    return 1.5 * solid / scene.mean_piece_volume()


def warn_sliver(sim, log=None) -> None:
    """warnings.warn (TimeStepWarning) naming the body when a sliver sets the time step
    (:func:`dem_core.limits.time_step_sliver`)."""
    from .limits import time_step_sliver
    found = time_step_sliver(sim)
    if found is None:
        return
    import warnings
    body, dt_body, median = found
    warnings.warn(TimeStepWarning(
        f"piece {body} (volume {sim.world.volume[body]:.3g} m^3) limits the time step to "
        f"{sim.dt:.3g} s: its own stable step {dt_body:.3g} s is {median / dt_body:.3g} x "
        f"below the median piece's {median:.3g} s (a sliver: the run takes that many times more "
        "steps; remove it or accept the cost)"), stacklevel=2)


class TimeStepWarning(UserWarning):
    """One body (a sliver) cuts the global time step far below the typical body's."""


def creation_rubble(scene: Scene, seed: int, n_particles: int | None = None):
    """The rubble of the creation: ``n_particles`` pieces, or (None) the first pieces of one
    seeded draw whose total volume is nearest to the scene's solid volume (1 - void) x profile
    volume below the level-ice underside (:meth:`dem_core.scene.RidgeParams.solid_volume`).
    The piece volumes scatter (coefficient of variation ~0.6), so a fixed count
    (:meth:`dem_core.scene.Scene.particle_count`) would miss the solid volume by several per
    cent from seed to seed (seed 7 of punch_small: -13 %)."""
    from .rubble import generate_rubble
    kwargs = scene.rubble_kwargs()
    kwargs["seed"] = seed
    thickness = kwargs.pop("thickness")
    if n_particles is not None:
        return generate_rubble(int(n_particles), thickness, **kwargs)
    target = scene.ridge.solid_volume(scene.water.density)
    n_draw = int(math.ceil(1.5 * scene.particle_count())) + 10
    while True:
        rubble = generate_rubble(n_draw, thickness, **kwargs)
        total = np.cumsum(rubble.volume)
        if total[-1] >= target:
            break
        n_draw *= 2
    k = int(np.searchsorted(total, target))          # total[k] >= target
    if k > 0 and target - total[k - 1] < total[k] - target:
        k -= 1
    return _first_pieces(rubble, k + 1)


def _first_pieces(rubble, k: int):
    """The RubbleSet of the first ``k`` pieces (a prefix of the flat arrays)."""
    import dataclasses
    vo, fo = rubble.vert_offset, rubble.face_offset
    return dataclasses.replace(
        rubble, n_edges=rubble.n_edges[:k].copy(), aabb=rubble.aabb[:k].copy(),
        vert_offset=vo[:k + 1].copy(), flat_vertices=rubble.flat_vertices[:vo[k]].copy(),
        face_offset=fo[:k + 1].copy(), flat_faces=rubble.flat_faces[:fo[k]].copy(),
        volume=rubble.volume[:k].copy(), area=rubble.area[:k].copy(),
        inertia=rubble.inertia[:k].copy())


def _plane_force_limit(scene: Scene, solid_volume: float) -> float:
    """Largest push, N, an auxiliary plane exerts (module docstring, step 5)."""
    r = scene.ridge
    return (_FORCE_LIMIT_FACTOR * (1.0 + r.friction_coefficient)
            * (scene.water.density - r.ice_density) * scene.scene.gravity * solid_volume)


@nb.njit(cache=True)
def _total_overlap_kernel(pair_a, pair_b, pair_volume, plane_normal, plane_offset, plane_active,
                          position, bounding_radius, vertices, face_normal, face_d, face_offset,
                          loop_offset, loop_vertex, vert_offset, volume, poly, out):
    """out[b] = (overlap volume of body b with all other bodies and active planes) / its
    volume: the quantity the engine's deep-overlap guard checks (forces.guard_kernel)."""
    n = out.shape[0]
    for b in range(n):
        out[b] = 0.0
    for m in range(pair_a.shape[0]):
        out[pair_a[m]] += pair_volume[m]
        out[pair_b[m]] += pair_volume[m]
    for b in range(n):
        for q in range(plane_normal.shape[0]):
            if not plane_active[q]:
                continue
            height = (plane_normal[q, 0] * position[b, 0] + plane_normal[q, 1] * position[b, 1]
                      + plane_normal[q, 2] * position[b, 2] - plane_offset[q])
            if height < bounding_radius[b]:
                out[b] += halfspace_clip_kernel(b, plane_normal[q], plane_offset[q], vertices,
                                                face_normal, face_d, face_offset, loop_offset,
                                                loop_vertex, vert_offset, poly)[0]
        out[b] /= volume[b]


def _total_overlap_fractions(sim, world: World, poly, out) -> np.ndarray:
    """Each body's total overlap / its volume at the last step (see _total_overlap_kernel)."""
    g = world.geometry
    _total_overlap_kernel(sim.pair_a, sim.pair_b, sim.pair_volume, world.plane_normal,
                          world.plane_offset, world.plane_active, world.position,
                          g.bounding_radius, sim.world_vertices, sim.world_face_normal,
                          sim.world_face_d, g.face_offset, g.loop_offset, g.loop_vertex,
                          g.vert_offset, world.volume, poly, out)
    return out


def _plane_overlap_fraction(sim, world: World, plane: int, poly) -> float:
    """Largest overlap volume / body volume of any body with ``plane`` (exact clip of the
    world-frame polyhedra, dem_core.overlap.halfspace_clip_kernel), at the last step."""
    g = world.geometry
    n = world.plane_normal[plane]
    d = world.plane_offset[plane]
    near = np.flatnonzero(world.position @ n - d < g.bounding_radius)
    if near.size == 0:
        return 0.0
    worst = 0.0
    for body in near:
        vol = halfspace_clip_kernel(int(body), n, float(d), sim.world_vertices,
                                    sim.world_face_normal, sim.world_face_d, g.face_offset,
                                    g.loop_offset, g.loop_vertex, g.vert_offset, poly)[0]
        worst = max(worst, vol / world.volume[body])
    return worst


def _activate_aux_planes(sim, world, scene, left, right, d_max):
    """Place both auxiliary planes just clear of the rubble and start them moving inward."""
    c = scene.creation
    gap = _PLANE_GAP_FRACTION * d_max
    verts = _world_vertices(world)
    for plane, sign in ((left, 1.0), (right, -1.0)):
        normal = world.plane_normal[plane]
        offset = float(np.min(verts @ normal)) - gap   # every vertex on the free side
        sim.set_plane(plane, offset=offset, velocity=(sign * c.plane_speed, 0.0, 0.0),
                      active=True)


def _world_vertices(world: World) -> np.ndarray:
    g = world.geometry
    rot = quaternion_to_matrix(world.quaternion)
    owner = np.repeat(np.arange(world.n_bodies), np.diff(g.vert_offset))
    return np.einsum("nij,nj->ni", rot[owner], g.vertices) + world.position[owner]


def ridge_profile_statistics(world: World, scene: Scene, *, d_max: float) -> dict:
    """Achieved keel depth, waterline width, keel width (m) and porosity (module docstring)."""
    r = scene.ridge
    rubble = np.flatnonzero(world.is_rubble)
    g = world.geometry
    verts_all = _world_vertices(world)
    owner = np.repeat(np.arange(world.n_bodies), np.diff(g.vert_offset))
    verts = verts_all[np.isin(owner, rubble)]
    x, y, z = verts[:, 0], verts[:, 1], verts[:, 2]
    z_top = r.level_ice_underside(scene.water.density)
    t = r.rubble_thickness
    # keel depth: median over y-columns of the deepest vertex in the central strip
    half_strip = 0.5 * max(r.keel_width, d_max)
    central = np.abs(x - r.center_x) <= half_strip
    mean_length = float(np.mean(world.geometry.bounding_radius[rubble])) * 2.0
    n_cols = max(1, int(r.length // max(mean_length, 1e-9)))
    col = np.clip((y[central] / r.length * n_cols).astype(int), 0, n_cols - 1)
    depth = -z[central]
    col_depth = np.full(n_cols, np.nan)
    for k in range(n_cols):
        sel = depth[col == k]
        if sel.size:
            col_depth[k] = sel.max()
    keel_depth_columns = (float(np.nanmedian(col_depth)) if np.any(np.isfinite(col_depth))
                          else 0.0)
    # primary: 95th percentile of the pieces' lowest-vertex depths in the central strip
    lowest = -np.minimum.reduceat(verts_all[:, 2], g.vert_offset[:-1])[rubble]
    strip_pieces = np.abs(world.position[rubble, 0] - r.center_x) <= half_strip
    depths = lowest[strip_pieces] if np.any(strip_pieces) else lowest
    keel_depth_p95 = float(np.percentile(depths, 95.0))
    # a packing against a flat bottom has its bottom layer's lowest vertices AT the bottom (about
    # 1/layers of the strip's pieces, > 5 % for fewer than 20 layers), so P95 is the bottom; the
    # former extrapolation z_u + (P95 - z_u)/0.95 (lowest vertices spread uniformly from the ice
    # to the bottom) read 5 % of the height too deep there (measured, docstring)
    keel_depth = keel_depth_p95

    def width_between(z_lo, z_hi):
        sel = (z >= z_lo) & (z <= z_hi)
        if np.count_nonzero(sel) < 2:
            return 0.0
        lo, hi = np.percentile(x[sel], [2.5, 97.5])
        return float(hi - lo) / 0.95     # a uniform band's full extent (robust to strays)

    # the two bands, one rubble thickness deep, measure the profile's width at their middles
    # (a band of a trapezoid spans the widths W(z_lo)..W(z_hi)); the achieved trapezoid is the
    # straight side line through them, read at the ice underside and at the keel bottom
    width_top_band = width_between(z_top - t, z_top + 1e-9)
    width_bottom_band = width_between(-keel_depth, -keel_depth + t)
    height = keel_depth + z_top          # from the level-ice underside down
    band_distance = height - t           # between the two band middles
    slope = ((width_top_band - width_bottom_band) / (2.0 * band_distance)
             if band_distance >= t else 0.0)     # bands overlapping: no slope read
    width_ice_underside = width_top_band + slope * t
    keel_width = max(width_bottom_band - slope * t, 0.0)
    profile_volume = (0.5 * (width_ice_underside + keel_width) * max(height, 0.0) * r.length)
    solid_volume = float(np.sum(world.volume[rubble]))
    porosity = 1.0 - solid_volume / profile_volume if profile_volume > 0 else float("nan")
    below_keel = float(np.mean(world.position[rubble, 2] < -r.keel_height))
    return dict(keel_depth=keel_depth, width_ice_underside=width_ice_underside,
                keel_width=keel_width, porosity=porosity, width_top_band=width_top_band,
                width_bottom_band=width_bottom_band, side_slope=slope,
                solid_volume=solid_volume,
                achieved_profile_volume=profile_volume,
                target_profile_volume=r.rubble_profile_volume(scene.water.density),
                fraction_of_centroids_below_target_keel=below_keel,
                max_depth=float(-z.min()), keel_depth_columns=keel_depth_columns,
                keel_depth_p95=keel_depth_p95,
                keel_depth_rule="P95, the 95th percentile of the lowest-vertex depths of the "
                "pieces whose centroid lies in |x - center_x| <= max(keel_width, d_max)/2",
                keel_depth_columns_rule="median over y-columns (mean piece bounding diameter "
                "wide) of the deepest rubble vertex in that strip",
                width_rule="(P97.5 - P2.5)/0.95 of the vertex x in the bands z_u - t..z_u and "
                "-keel_depth..-keel_depth + t (t the rubble thickness), i.e. the widths at the "
                "band middles; the side line through them read at z_u and -keel_depth")


def ridge_arrays(world: World, sim, rubble=None) -> dict:
    """The ridge-file arrays (dem_core.ridgefile.REQUIRED_ARRAYS + some optional) of the rubble."""
    idx = np.flatnonzero(world.is_rubble)
    if idx.size != world.n_bodies or not np.array_equal(idx, np.arange(idx.size)):
        raise ValueError("world: a ridge file holds rubble only, bodies 0..N-1")
    g = world.geometry
    mass = 1.0 / world.inverse_mass[idx]
    arrays = dict(
        position=world.position.copy(), quaternion=world.quaternion.copy(),
        velocity=world.velocity.copy(), angular_velocity=world.omega_world(),
        mass=mass, inertia=world.inertia.copy(), vert_offset=g.vert_offset.copy(),
        vertices=g.vertices.copy(), tri_offset=g.tri_offset.copy(),
        triangles=g.triangles.copy(), density=world.density.copy(),
        young_modulus=world.young.copy())
    if sim is not None and sim.step_count > 0:   # forces of the last step's state
        arrays["acceleration"] = sim.force[idx] / mass[:, None]
    if rubble is not None:
        arrays["n_edges"] = np.asarray(rubble.n_edges, dtype=np.int64)
        arrays["aabb"] = np.asarray(rubble.aabb, dtype=float)
    return arrays


def save_built_ridge(path, build: RidgeBuild):
    """Write ``build`` as a ridge file (atomic); returns the path."""
    return save_ridge(path, build.arrays, build.metadata)


def _json_clean(obj):
    if isinstance(obj, dict):
        return {str(k): _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
