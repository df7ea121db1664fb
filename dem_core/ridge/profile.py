"""Ridge creation, the rubble and its profile (source study §4.1, steps 1-2 of the procedure;
the creation loop, steps 3-6: :mod:`dem_core.ridge.creation`): the rubble of a creation, its
grid placement, and the achieved profile measured on a built ridge.

Procedure (every choice the source leaves open is marked "assumed"):

1. Rubble: the profile the rubble fills is the scene's trapezoid between the level-ice underside
   (z = -rho_i/rho_w h: the rubble cannot rise above the ice) and the keel bottom z =
   -keel_height (measured from the waterline, as the keel depth of the ridge file and the punch
   schedule). Its solid volume (1 - void) x that profile's volume
   (:meth:`dem_core.config.scene.RidgeParams.solid_volume`) is matched by the first pieces of one seeded
   :func:`dem_core.generate_rubble` draw whose total volume is nearest to it
   (:func:`creation_rubble`); :meth:`dem_core.config.scene.Scene.particle_count` is the expected count.
2. Grid placement (method planes; eq. 44, Fig. 32): d_max = the largest AABB diagonal of all pieces. Rows of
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
   deepening it. Measured figures: docs/ridge_creation.md.

Method mould (the default, :mod:`dem_core.ridge.creation`) replaces step 2 by
:func:`mould_placement`: every piece inside the target profile, shrunk to fit its lattice cell
and the walls, to be grown in place; the lattice's spare cells inside the rows, each row's
outermost pieces at the side lines (side slope <= 1.9), a triangular keel's lowest pieces turned
into its apex.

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

The measured figures behind these choices (even rows against the profile fill, full scale and
small; the former keel-depth extrapolation) are in docs/ridge_creation.md.
"""
from __future__ import annotations

import math

import numpy as np

from dem_core.config.scene import Scene
from dem_core.engine.quaternion import quaternion_to_matrix
from dem_core.engine.world import World

__all__ = ["ORIENTATIONS", "PROFILE_KEYS", "creation_rubble", "grid_placement", "keel_depth_p95",
           "mould_placement", "mould_scene", "ridge_profile_statistics", "side_normals",
           "side_slope", "world_vertices"]

ORIENTATIONS = ("aligned", "random")
_GRID_GAP = 1.001            # cell size factor: pieces start apart, never touching
#: the profile figures of :func:`ridge_profile_statistics` that must be finite after a creation
PROFILE_KEYS = ("keel_depth", "width_ice_underside", "keel_width", "porosity",
                "width_top_band", "width_bottom_band", "keel_depth_columns", "max_depth")


def creation_rubble(scene: Scene, seed: int, n_particles: int | None = None):
    """The rubble of the creation: ``n_particles`` pieces, or (None) the first pieces of one
    seeded draw whose total volume is nearest to the scene's solid volume (1 - void) x profile
    volume below the level-ice underside (:meth:`dem_core.config.scene.RidgeParams.solid_volume`).
    The piece volumes scatter (coefficient of variation ~0.6), so a fixed count
    (:meth:`dem_core.config.scene.Scene.particle_count`) would miss the solid volume by several per
    cent from seed to seed (seed 7 of punch_small: -13 %)."""
    from dem_core.rubble.shapes import generate_rubble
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


_MOULD_FIT = 0.92            # a placed piece fills at most this fraction of its cell (a gap)
# the mould's rows (mould_placement; measured: docs/ridge_creation.md, 2026-12-24, night)
_MOULD_OUTER_FIRST = True    # the lattice's spare cells drawn inside the rows, not at their ends
_MOULD_FLUSH = True          # each row's outermost pieces touching the side lines ...
_MOULD_FLUSH_MAX_SLOPE = 1.9  # ... where the side slope s is at most this (assumed: measured
                             # better at 1 and 1.8, worse at 2.0 and 2.17)
_MOULD_APEX = True           # a triangular keel's lowest pieces turned into its apex
_MOULD_EDGE_ALLOWANCE = 0.25  # rubble thicknesses: the mould's side lines outside the target's,
                              # where the rows are flush (s <= _MOULD_FLUSH_MAX_SLOPE)


def mould_scene(scene: Scene) -> Scene:
    """The scene whose keel profile the mould's side walls and lattice follow: where the rows
    are flush (side slope s <= _MOULD_FLUSH_MAX_SLOPE), the target's with each side line moved
    _MOULD_EDGE_ALLOWANCE rubble thicknesses outward (horizontally; the same slope, the keel
    bottom as much wider); elsewhere the target's. The rubble and every target stay the
    scene's. Why: the pieces pressed against a side line touch it at their corners, so the
    ice fraction averaged along the ridge falls below half the target's (the measured
    envelope's edge) a few mm inside it; a quarter thickness out, punch_small's widths read
    within 3.1 % (1.5-3.8 cm narrow per side at 3/4 depth without it) and the steep box's
    3/4-depth width -4.2 / -16.9 / -6.5 % (-5.9 / -24.5 / -9.6 %); on the Table 10 slice
    (s = 2.17, rows not flush) 10 mm out made the shape worse (RMS 6.6-10.7 % against
    5.7-6.1 %; docs/ridge_creation.md, 2026-12-24, night)."""
    import dataclasses
    r = scene.ridge
    d = _MOULD_EDGE_ALLOWANCE * r.rubble_thickness
    if d == 0.0 or not _MOULD_FLUSH or side_slope(r) > _MOULD_FLUSH_MAX_SLOPE:
        return scene
    return dataclasses.replace(scene, ridge=dataclasses.replace(
        r, width_waterline=r.width_waterline + 2.0 * d, keel_width=r.keel_width + 2.0 * d))


def mould_placement(rubble, scene: Scene, *, orientation: str = "aligned",
                    seed: int | None = None):
    """Positions (n,3) m, orientations (n,4) and start scales (n,) of the mould creation
    (:mod:`dem_core.ridge.creation`, method "mould"): every piece inside the target profile,
    spread over it, shrunk about its centroid so that no two pieces and no piece and mould
    wall (level-ice underside, the side lines, the keel bottom) overlap.

    Cells (assumed): a lattice of boxes lam (D, D, T), D and T the pieces' mean plan diameter
    (twice the largest vertex distance from the centroid in x-y) and mean thickness, in layers
    from the level-ice underside down; each layer holds floor(w / lam D) cells across its width
    w at the layer's mid-height, and the rows along y spread over the ridge length. lam is the
    largest value (from the one that gives one cell per piece's share of the profile volume,
    down in steps of 2 %) with at least n cells. n cells are drawn (seeded): the outermost cell
    at each end of every row first, the rest at random, so the lattice's spare cells are holes
    inside the pack, not notches in its flanks.
    Pieces (``orientation`` "aligned", the default): flat as generated, turned by a random yaw
    about z; "random": uniformly random orientations. Aligned, each row's pieces (one layer,
    one y) are spread along x so that the outermost touch the side lines at their centroid's
    height and the gaps between them are equal (a row whose pieces are wider than that keeps the
    cell centres), where the side slope s <= _MOULD_FLUSH_MAX_SLOPE: the side line then
    overlaps the piece's lower outer corner by s t / 2 at full size, and the wall pushes it
    along its normal, s times more up than in (measured: the rows closer to the target at
    s = 1 and 1.8, the Table 10 slice's at s = 2.17 and ship_small's at s = 2.0 worse than the
    cell centres); and in a triangular keel (keel width < one cell) the lowest piece of each row
    of the layers one cell wide is turned parallel to a side line (alternately the left and the
    right one; its longest plan edge along y, lowest) and wedged into the apex: a flat plate
    a wide cannot reach closer than a / (2 s) to the apex of side slope s (steep box scene:
    8-10 % of its depth).
    Each piece's start scale is the largest <= 1 that keeps it inside its cell in y and z, inside
    its share of its row in x (with a gap, x _MOULD_FIT), inside the walls, and a turned piece
    apart from its neighbours (both shrunk until a face normal of one separates them).
    Returns (positions, quaternions, scales, info) with info = dict(d_max, cell (3,), cells,
    layers, mean_scale, start_solid_fraction, turned)."""
    if orientation not in ORIENTATIONS:
        raise ValueError(f"orientation: must be one of {', '.join(ORIENTATIONS)}, got "
                         f"{orientation!r}")
    r = scene.ridge
    rho_w = scene.water.density
    n = len(rubble.volume)
    vo = rubble.vert_offset
    v = rubble.flat_vertices
    owner = np.repeat(np.arange(n), np.diff(vo))
    plan_radius = np.zeros(n)
    np.maximum.at(plan_radius, owner, np.hypot(v[:, 0], v[:, 1]))
    lo = np.minimum.reduceat(v, vo[:-1], axis=0)
    hi = np.maximum.reduceat(v, vo[:-1], axis=0)
    d_max = float(np.max(np.linalg.norm(hi - lo, axis=1)))
    diameter, thickness = 2.0 * plan_radius, hi[:, 2] - lo[:, 2]
    cell_shape = np.array([diameter.mean(), diameter.mean(), thickness.mean()])
    z_top = r.level_ice_underside(rho_w)
    volume = r.rubble_profile_volume(rho_w)
    lam = (volume / max(n, 1) / float(np.prod(cell_shape))) ** (1.0 / 3.0)
    for _ in range(400):
        cells, layers, pitch_y = _mould_cells(r, z_top, lam * cell_shape)
        if len(cells) >= n:
            break
        lam *= 0.98
    else:
        raise ValueError("ridge: the keel profile holds fewer lattice cells than the "
                         f"{n} pieces need (the profile is too small for the rubble)")
    cell = lam * cell_shape
    rng = np.random.default_rng(np.random.SeedSequence(scene.seed if seed is None
                                                       else seed).spawn(1)[0])
    chosen = cells[_draw_cells(cells, n, rng)]
    if orientation == "random":
        quats = _random_quaternions(rng, n)
    else:
        yaw = 2.0 * np.pi * rng.random(n)
        quats = np.column_stack([np.cos(0.5 * yaw), np.zeros(n), np.zeros(n),
                                 np.sin(0.5 * yaw)])
    centres = chosen[:, :3].copy()
    share = np.column_stack([centres[:, 0] - 0.5 * chosen[:, 3],
                             centres[:, 0] + 0.5 * chosen[:, 3]])   # x share of each piece
    turned = np.zeros(n, dtype=bool)
    if (orientation == "aligned" and _MOULD_FLUSH
            and side_slope(r) <= _MOULD_FLUSH_MAX_SLOPE):
        share = _flush_rows(rubble, scene, centres, quats, share)
    if orientation == "aligned" and _MOULD_APEX and r.keel_width < cell[0]:
        turned = _turn_apex_pieces(rubble, scene, centres, quats, cell)
    scale = _start_scales(rubble, scene, centres, quats, share, (pitch_y, cell[2]), turned)
    if not np.all(scale > 0.05):
        raise ValueError("ridge: a piece would start below 5 % of its size in the mould "
                         "(the keel profile is too small for the rubble pieces)")
    info = dict(d_max=d_max, cell=cell.tolist(), cells=int(len(cells)), layers=int(layers),
                mean_scale=float(scale.mean()), turned=int(turned.sum()),
                start_solid_fraction=float(np.sum(rubble.volume * scale ** 3) / volume))
    return centres, quats, scale, info


def _draw_cells(cells, n, rng):
    """Indices (sorted) of the n cells drawn from the lattice (mould_placement): the outermost
    cell at each end of every row first (_MOULD_OUTER_FIRST), the others at random."""
    priority = rng.random(len(cells))
    if _MOULD_OUTER_FIRST:
        for idx in _rows(cells[:, :3]):
            priority[idx[[0, -1]]] -= 1.0
    return np.sort(np.argsort(priority, kind="stable")[:n])


def _rows(centres):
    """The lattice rows (one layer, one y): index arrays, each sorted by x."""
    _, row = np.unique(np.round(centres[:, [2, 1]], 9), axis=0, return_inverse=True)
    row = row.reshape(-1)
    out = []
    for k in range(int(row.max()) + 1 if row.size else 0):
        idx = np.flatnonzero(row == k)
        out.append(idx[np.argsort(centres[idx, 0], kind="stable")])
    return out


def _rotated_vertices(rubble, quats):
    """(vertices about each centroid in the world frame (NV, 3), owner (NV,))."""
    vo = rubble.vert_offset
    owner = np.repeat(np.arange(len(vo) - 1), np.diff(vo))
    rot = quaternion_to_matrix(quats)
    return np.einsum("nij,nj->ni", rot[owner], rubble.flat_vertices), owner


def _flush_rows(rubble, scene, centres, quats, share):
    """Spread each row's pieces along x (in place in ``centres``): the outermost touching the
    side lines at their centroid's height, equal gaps between the pieces' full-size extents;
    returns each piece's x share (its extent and half the gaps beside it; the outer ones to
    the side lines)."""
    r = scene.ridge
    wv, owner = _rotated_vertices(rubble, quats)
    lo = np.minimum.reduceat(wv[:, 0], rubble.vert_offset[:-1])
    hi = np.maximum.reduceat(wv[:, 0], rubble.vert_offset[:-1])
    share = share.copy()
    for idx in _rows(centres):
        if idx.size < 2:
            continue
        half = np.array([r.half_width_at(z) for z in centres[idx, 2]])
        x0 = r.center_x - half[0] - lo[idx[0]]
        x1 = r.center_x + half[-1] - hi[idx[-1]]
        extent = hi[idx] - lo[idx]
        free = (x1 + lo[idx[-1]]) - (x0 + hi[idx[0]]) - float(extent[1:-1].sum())
        if not free > 0.0:
            continue              # wider than the row: the cell centres stay
        gap = free / (idx.size - 1)
        x = x0 + np.concatenate([[0.0], np.cumsum(hi[idx[:-1]] + gap - lo[idx[1:]])])
        centres[idx, 0] = x
        edges = x[:-1] + hi[idx[:-1]] + 0.5 * gap
        share[idx, 0] = np.concatenate([[-np.inf], edges])
        share[idx, 1] = np.concatenate([edges, [np.inf]])
    return share


def _turn_apex_pieces(rubble, scene, centres, quats, cell):
    """In a triangular keel, the lowest piece of each row of the layers narrower than two
    cells turned parallel to a side line (alternately left and right along y), its longest
    plan edge along y at its lowest side, and wedged into the apex (touching both side lines);
    ``centres`` and ``quats`` in place. Returns the turned pieces (bool, n)."""
    r = scene.ridge
    n = len(centres)
    width = np.array([2.0 * r.half_width_at(z) for z in centres[:, 2]])
    narrow = np.flatnonzero(width < 2.0 * cell[0])
    turned = np.zeros(n, dtype=bool)
    if narrow.size == 0:
        return turned
    theta = math.atan(1.0 / side_slope(r))
    n_left, n_right = side_normals(scene)
    half_wl = 0.5 * r.width_waterline
    d_left = float(n_left[0] * (r.center_x - half_wl))
    d_right = float(n_right[0] * (r.center_x + half_wl))
    vo, v = rubble.vert_offset, rubble.flat_vertices
    ys = np.round(centres[narrow, 1], 9)
    for k, y in enumerate(np.unique(ys)):
        row = narrow[ys == y]
        i = int(row[np.argmin(centres[row, 2])])
        side = 1.0 if k % 2 == 0 else -1.0        # +1: parallel to the left side line
        q = _quaternion_product(np.array([math.cos(0.5 * side * theta), 0.0,
                                          math.sin(0.5 * side * theta), 0.0]),
                                _edge_yaw(v[vo[i]:vo[i + 1]], side))
        wv = v[vo[i]:vo[i + 1]] @ quaternion_to_matrix(q[None])[0].T
        # touching both side lines: n.p = d - min(n.wv) for each
        a = np.array([[n_left[0], n_left[2]], [n_right[0], n_right[2]]])
        b = np.array([d_left - float((wv @ n_left).min()), d_right - float((wv @ n_right).min())])
        px, pz = np.linalg.solve(a, b)
        pz = max(pz, -r.keel_height - float(wv[:, 2].min()))
        centres[i] = (px, centres[i, 1], pz)
        quats[i] = q
        turned[i] = True
    return turned


def _quaternion_product(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _edge_yaw(verts, side):
    """The yaw quaternion that turns the piece's longest plan edge parallel to y at its largest
    x (side +1: turned parallel to the left side line, the piece descends toward +x) or its
    smallest x (side -1)."""
    from scipy.spatial import ConvexHull
    xy = verts[:, :2]
    pts = xy[ConvexHull(xy).vertices]
    d = np.roll(pts, -1, axis=0) - pts
    k = int(np.argmax(np.hypot(d[:, 0], d[:, 1])))
    psi = 0.5 * math.pi - math.atan2(d[k, 1], d[k, 0])
    x = pts[:, 0] * math.cos(psi) - pts[:, 1] * math.sin(psi)
    if (side > 0) != bool(x[k] >= x.max() - 1e-9 * max(abs(x).max(), 1e-300)):
        psi += math.pi
    return np.array([math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi)])


def _start_scales(rubble, scene, centres, quats, share, cell_yz, turned):
    """Each piece's start scale (mould_placement): inside its cell in y and z and its x share
    (a turned piece: neither), inside the walls, a turned piece apart from its neighbours."""
    r = scene.ridge
    n = len(centres)
    wv, owner = _rotated_vertices(rubble, quats)
    vo = rubble.vert_offset
    lo = np.minimum.reduceat(wv, vo[:-1], axis=0)
    hi = np.maximum.reduceat(wv, vo[:-1], axis=0)
    reach = np.maximum(-lo, hi)
    with np.errstate(invalid="ignore"):
        scale = np.minimum.reduce([
            _MOULD_FIT * 0.5 * cell_yz[0] / np.maximum(reach[:, 1], 1e-300),
            _MOULD_FIT * 0.5 * cell_yz[1] / np.maximum(reach[:, 2], 1e-300),
            _MOULD_FIT * (centres[:, 0] - share[:, 0]) / np.maximum(-lo[:, 0], 1e-300),
            _MOULD_FIT * (share[:, 1] - centres[:, 0]) / np.maximum(hi[:, 0], 1e-300),
            np.ones(n)])
    scale[turned] = 1.0
    # the walls (solid n.x <= d, n into the free side): n.(p + s R v) >= d for every vertex
    n_left, n_right = side_normals(scene)
    half_wl = 0.5 * r.width_waterline
    walls = [(n_left, float(n_left[0] * (r.center_x - half_wl))),
             (n_right, float(n_right[0] * (r.center_x + half_wl))),
             (np.array([0.0, 0.0, 1.0]), -r.keel_height),
             (np.array([0.0, 0.0, -1.0]), -r.level_ice_underside(scene.water.density))]
    for normal, offset in walls:
        room = centres @ normal - offset                      # >= 0: the centre is inside
        extent = np.zeros(n)
        np.maximum.at(extent, owner, -(wv @ normal))
        scale = np.minimum(scale, _MOULD_FIT * np.maximum(room, 0.0)
                           / np.maximum(extent, 1e-300))
    for i in np.flatnonzero(turned):
        _separate_turned(rubble, i, centres, quats, wv, scale)
    return scale


def _separate_turned(rubble, i, centres, quats, wv, scale):
    """Shrink turned piece i and each neighbour it may touch (bounding spheres) by a common
    factor until a face normal of one of them separates the two (with a gap; sufficient, not
    necessary, for convex pieces); ``scale`` in place."""
    vo = rubble.vert_offset
    radius = np.linalg.norm(wv, axis=1)
    radius = np.maximum.reduceat(radius, vo[:-1])
    axes_i = _face_normals(rubble, i, quats[i])
    a = wv[vo[i]:vo[i + 1]]
    for j in range(len(centres)):
        if j == i or (np.linalg.norm(centres[i] - centres[j])
                      > scale[i] * radius[i] + scale[j] * radius[j]):
            continue
        axes = np.vstack([axes_i, _face_normals(rubble, j, quats[j])])
        b = wv[vo[j]:vo[j + 1]]
        gap = 1e-3 * float(radius[i] + radius[j])

        def apart(f):
            return _separated(centres[i], f * scale[i] * a, centres[j], f * scale[j] * b,
                              axes, gap)
        if apart(1.0):
            continue
        lo_f, hi_f = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo_f + hi_f)
            lo_f, hi_f = (mid, hi_f) if apart(mid) else (lo_f, mid)
        scale[i] *= _MOULD_FIT * lo_f
        scale[j] *= _MOULD_FIT * lo_f


def _face_normals(rubble, i, quat):
    """Unit outward normals of piece i's triangles in the world frame (duplicates merged)."""
    fo, f, v = rubble.face_offset, rubble.flat_faces, rubble.flat_vertices
    tri = f[fo[i]:fo[i + 1]]
    nrm = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
    length = np.linalg.norm(nrm, axis=1)
    keep = length > 1e-12 * length.max()
    nrm = np.unique(np.round(nrm[keep] / length[keep, None], 9), axis=0)
    return nrm @ quaternion_to_matrix(np.asarray(quat)[None])[0].T


def _separated(pa, a, pb, b, axes, gap):
    """Whether one of ``axes`` separates the point sets pa + a and pb + b by more than gap."""
    for axis in axes:
        da, db = a @ axis + pa @ axis, b @ axis + pb @ axis
        if da.max() + gap <= db.min() or db.max() + gap <= da.min():
            return True
    return False


def _mould_cells(ridge, z_top, cell):
    """Cell centres and widths (k, 4: x, y, z, width in x) of the mould lattice, the layer
    count and the pitch along y (mould_placement)."""
    rows = max(1, int(ridge.length // cell[1]))
    pitch_y = ridge.length / rows
    y = (np.arange(rows) + 0.5) * pitch_y
    out = []
    layer = 0
    while True:
        z_hi = z_top - layer * cell[2]
        z_lo = z_hi - cell[2]
        if z_lo < -ridge.keel_height - 1e-12:
            break
        z_mid = 0.5 * (z_hi + z_lo)
        width = 2.0 * ridge.half_width_at(z_mid)
        m = int(width // cell[0])
        if m > 0:
            pitch_x = width / m
            for x in ridge.center_x + (np.arange(m) - 0.5 * (m - 1)) * pitch_x:
                for yy in y:
                    out.append((x, yy, z_mid, pitch_x))
        layer += 1
    return np.array(out, dtype=float).reshape(-1, 4), layer, pitch_y


def _profile_depth_over(ridge, z_top, column_x, width):
    """Mean depth (m) of the keel profile below z_top over each column [x - w/2, x + w/2]:
    down to the keel bottom within the keel width, to the side line outside it."""
    offsets = (np.arange(64) + 0.5) / 64 - 0.5                 # midpoint rule, 64 points
    xs = column_x[:, None] + offsets[None, :] * width
    s = side_slope(ridge)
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


def side_slope(ridge) -> float:
    """s: the keel's half-width increase per unit height (-), the side lines' slope."""
    return (ridge.width_waterline - ridge.keel_width) / (2.0 * ridge.keel_height)


def side_normals(scene: Scene):
    s = side_slope(scene.ridge)
    norm = math.hypot(1.0, s)
    return np.array([1.0, 0.0, s]) / norm, np.array([-1.0, 0.0, s]) / norm


def world_vertices(world: World) -> np.ndarray:
    g = world.geometry
    rot = quaternion_to_matrix(world.quaternion)
    owner = np.repeat(np.arange(world.n_bodies), np.diff(g.vert_offset))
    return np.einsum("nij,nj->ni", rot[owner], g.vertices) + world.position[owner]


def keel_depth_p95(world: World, scene: Scene, d_max: float) -> float:
    """The keel depth (m) the achieved profile reads (module docstring: P95 of the pieces'
    lowest-vertex depths in the central strip); the creation's hold checks it."""
    r = scene.ridge
    return _keel_depth_p95(world, r, world_vertices(world), 0.5 * max(r.keel_width, d_max))


def _keel_depth_p95(world, ridge, verts, half_strip):
    rubble = np.flatnonzero(world.is_rubble)
    lowest = -np.minimum.reduceat(verts[:, 2], world.geometry.vert_offset[:-1])[rubble]
    strip = np.abs(world.position[rubble, 0] - ridge.center_x) <= half_strip
    return float(np.percentile(lowest[strip] if np.any(strip) else lowest, 95.0))


def ridge_profile_statistics(world: World, scene: Scene, *, d_max: float) -> dict:
    """Achieved keel depth, waterline width, keel width (m) and porosity (module docstring)."""
    r = scene.ridge
    rubble = np.flatnonzero(world.is_rubble)
    g = world.geometry
    verts_all = world_vertices(world)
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
    keel_depth_p95 = _keel_depth_p95(world, r, verts_all, half_strip)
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
