"""The achieved keel profile of a ridge, measured from its bodies' vertices alone.

Independent of the creation's own statistics (:mod:`dem_core.ridge.profile`): the input is the
bodies' geometry only (centroid position, unit quaternion body-to-world, body-frame vertices and
outward triangles of each convex piece, the ridge-file layout), the target is the scene's keel
profile (:class:`dem_core.config.scene.RidgeParams` and the water density). Conventions: x across the
ridge, y along it (end walls at y = 0 and y = length), z up, the waterline at z = 0; depths are
positive down from the waterline; the rubble fills the target trapezoid between the level-ice
underside z_u = -rho_i/rho_w h and the keel bottom z = -keel_height.

Sampling (:func:`measure_profile`). A regular grid of square cells ``cell`` wide (5 mm by
default; keel_height/200 for keels deeper than 1 m) in x and y: x edges at
``center_x + k cell``, y edges at ``k cell``. Each convex piece is the intersection of the
half-spaces n.p <= d of its triangles' planes (world frame). For every (x, y) column centre
inside the piece's bounding box the faces with n_z > 0 bound z from above, those with n_z < 0
from below, and the vertical ones (|n_z| <= 1e-9) accept or reject the column: the piece's solid
in that column is the exact z interval [z_lo, z_hi] (the grid points of the column tested
against every face at once, with no sampling error in z). From these intervals, accumulated over
all pieces (vectorised numpy, per piece):

- the x-z ice-fraction map: the ice length in each (x column, z row) cell summed over y, divided
  by the ridge length (fraction averaged over y; z rows ``cell`` high, edges at z_u + k cell so
  one row edge lies on the ice underside). Where pieces overlap their ice counts twice, as in
  the sum of the piece volumes (contact overlaps are a fraction of a per cent of the volume).
- the plan view: the depth of the deepest ice in each (x, y) column (NaN where none);
- the ice volume: sum of the interval lengths x cell^2, checked against the sum of the piece
  volumes from their triangles (divergence theorem): ``ice_volume_error_pct`` (sampling in x and
  y only; a few 0.1 % at most for pieces ten cells wide, less in sum over many pieces).

Figures (the report, :func:`measure_profile`; its keys below). Each compared figure is a dict
``target``, ``achieved``, ``unit`` and ``error_pct`` (relative, %) or, for the centre offsets,
``error`` (m); the widths also give the ``z`` they are read at. None where there is nothing to
measure (JSON has no NaN).

- ``keel_depth``: the 95th percentile over the y-bins (``y_bin``, 5 cm, edges at k y_bin; the
  bins within one bin of either end wall left out) of the depth of the deepest ice in each bin
  over the central strip |x - center_x| <= ``central_half_width`` (default max(keel_width/2,
  0.1 m)); a bin without ice there counts as the ice underside's depth. ``keel_depth_mean`` and
  ``keel_depth_max`` are the mean and the maximum over the same bins.
- widths: in each z row, the row's left and right edges are the outermost points where the
  y-averaged ice fraction crosses the threshold ``threshold`` (default half the target solid
  fraction, (1 - void_fraction)/2: rubble at the target porosity is well inside, a fringe of
  scattered pieces is not; linear between cell centres; a row that never reaches it has no
  width). The width at a depth is interpolated between row centres, each against the target
  width at the same z. The width "at the ice underside" is read at the middle of the top rubble
  layer, z = z_u - rubble_thickness/2: flat pieces t thick under the ice fill a side line of
  slope s (half-width per depth) only up to their lower outer corners, so even a perfect
  staircase of t layers, each as wide as the target at its middle, is s t / 2 per side narrow
  in the first rows under the ice and exact at the layer's middle. ``width_first_row``: the
  first row under z_u (its centre half a cell below), reported, not checked. Widths at 1/4,
  1/2, 3/4 of the target keel depth (z = -f
  keel_height), each against the target width 2 half_width_at(z) there (0 below the keel).
- ``porosity_envelope``: 1 - ice / volume inside the built envelope: the rows under the ice
  underside that have a width, each between its left and right edges, times the ridge length
  (the ice in a row is the fraction map integrated over its edges, partial cells pro rata).
  ``ice_outside_envelope_pct``: the share of the ice volume outside it (above z_u, in the
  sub-threshold fringe, strays).
- ``porosity_target``: 1 - (ice inside the target trapezoid between z_u and -keel_height,
  exact in z: each column's ice intervals clipped to the trapezoid's z range at that x) /
  :meth:`rubble_profile_volume`; both against the target void fraction.
- ``centre_offset_centroid``: x of the ice's centroid - center_x; ``centre_offset_half_depth``:
  the midpoint of the row edges at half the target keel depth - center_x.
- ``rms_shape_error``: the RMS distance between the built outline and the target outline, in %
  of keel_height. Each outline is a half-section: the target from (half_width_at(z_u), z_u) down
  its side line to (keel_width/2, -keel_height) and along the bottom to the axis; the built one
  the staircase of its rows (half the row's width, 0 where none, over the row's height) from the
  first row under z_u down to the lowest row with a width, then along that row's lower edge to
  the axis. The distance from each point of one outline to the nearest point of the other is
  taken both ways (each outline sampled at cell/8 along its length, midpoint rule) and the two
  pooled by length: the symmetric RMS deviation of shape metrology. Distances are normal to the
  outline, so a side line of slope s (half-width per depth) counts a horizontal miss e as
  e / sqrt(1 + s^2) and a flat bottom 5 mm too high as 5 mm. Half-widths make it the shape
  only: the centre offset is reported on its own.
- ``rms_half_width_error``: the root mean square, over the rows from z_u down to the deeper of
  the built bottom and -keel_height, of (built half-width - target half-width), in % of
  keel_height: horizontal misses only. A side line of slope s reads sqrt(1 + s^2) times its
  normal miss, and the one row straddling a flat keel bottom counts its whole half-width.
  Reported, not checked against the tolerance.
- ``fraction_in_target_by_depth``: [depth top, depth bottom, ice fraction inside the target's
  width] in bands max(2 cm, keel_height/15) deep from z_u to the keel bottom;
  ``ice_below_keel_pct``: the share of the ice below the target keel bottom.
- also: ``keel_depth_bins`` (bins used), ``deepest_ice`` (m, anywhere), ``envelope_bottom_depth``
  (m), ``ice_volume`` / ``piece_volume`` (m^3) and ``ice_volume_error_pct``, ``ice_in_envelope``,
  ``ice_in_target``, ``target_profile_volume`` (m^3), the settings (``cell``, ``y_bin``,
  ``central_half_width``, ``threshold``), the target's ``ice_underside_z``,
  ``target_keel_depth``, ``target_void_fraction``, ``center_x``, ``ridge_length``, and
  ``warnings`` (:func:`profile_warnings`).

:func:`format_profile_report` prints them as a table quantity / target / achieved / error and a
``WARNING: ...`` line naming every figure off by more than 5 % (depth, widths and porosities
relative; centre offsets over 2 cm absolute; RMS shape error over 5 % of keel height; an ice
volume that differs from the pieces' by more than 1 %).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from dem_core.rubble import keel

__all__ = ["ProfileMaps", "ProfileMeasurement", "format_profile_report", "measure_profile",
           "measure_ridge", "profile_warnings", "TOLERANCE_PCT",
           "CENTRE_TOLERANCE"]

TOLERANCE_PCT = 5.0         # relative error of depth, widths, porosities; RMS shape error
CENTRE_TOLERANCE = 0.02     # m, centre offsets
VOLUME_TOLERANCE_PCT = 1.0  # measured ice volume against the pieces' volumes
_VERTICAL = 1e-9            # |n_z| below which a face is vertical


@dataclass
class ProfileMaps:
    """The sampled maps (for plots). Shapes: nx x-columns, ny y-columns, nz z-rows (ascending)."""

    cell: float
    x_edges: np.ndarray           # (nx + 1,) m
    y_edges: np.ndarray           # (ny + 1,) m
    z_edges: np.ndarray           # (nz + 1,) m, ascending
    fraction_xz: np.ndarray       # (nx, nz) ice fraction averaged over the ridge length
    deepest_xy: np.ndarray        # (nx, ny) depth (m, positive down) of the deepest ice; NaN none
    row_left: np.ndarray          # (nz,) built envelope's left edge per row (NaN: no width)
    row_right: np.ndarray         # (nz,) right edge

    @property
    def x_centres(self):
        return 0.5 * (self.x_edges[1:] + self.x_edges[:-1])

    @property
    def z_centres(self):
        return 0.5 * (self.z_edges[1:] + self.z_edges[:-1])


@dataclass
class ProfileMeasurement:
    """``report``: JSON-serialisable dict (module docstring); ``maps``: :class:`ProfileMaps`."""

    report: dict
    maps: ProfileMaps = field(repr=False)


def _rotation_matrices(q: np.ndarray) -> np.ndarray:
    """(n, 3, 3) body-to-world rotations of unit quaternions (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)


def _bodies(bodies) -> Mapping[str, np.ndarray]:
    arrays = getattr(bodies, "arrays", bodies)   # a RidgeData or a mapping of its arrays
    need = ("position", "quaternion", "vertices", "vert_offset", "triangles", "tri_offset")
    missing = [k for k in need if k not in arrays]
    if missing:
        raise ValueError(f"measure_profile: bodies lack {', '.join(missing)}")
    return {k: np.asarray(arrays[k]) for k in need}


def _pieces(b):
    """(world vertices (k, 3), face normals (f, 3), offsets (f,), volume) of each piece: its
    outward triangles' planes n.p <= d in the world frame (degenerate triangles left out), its
    volume from the triangles (divergence theorem, body frame)."""
    rot = _rotation_matrices(b["quaternion"])
    vo, to = b["vert_offset"], b["tri_offset"]
    n_pieces = len(vo) - 1
    v_owner = np.repeat(np.arange(n_pieces), np.diff(vo))
    t_owner = np.repeat(np.arange(n_pieces), np.diff(to))
    verts = b["vertices"]
    world = np.einsum("nij,nj->ni", rot[v_owner], verts) + b["position"][v_owner]
    tri = b["triangles"]
    a, bb, c = verts[tri[:, 0]], verts[tri[:, 1]], verts[tri[:, 2]]
    volume = np.einsum("ij,ij->i", a, np.cross(bb, c)) / 6.0
    volumes = np.add.reduceat(volume, to[:-1])
    n = np.cross(bb - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    scale = np.maximum.reduceat(norm, to[:-1])[t_owner]
    keep = norm > 1e-14 * np.maximum(scale, 1e-300)
    n = n / np.where(keep, norm, 1.0)[:, None]
    nw = np.einsum("nij,nj->ni", rot[t_owner], n)
    d = np.einsum("ij,ij->i", n, a) + np.einsum("ij,ij->i", nw, b["position"][t_owner])
    for i in range(n_pieces):
        sl = slice(to[i], to[i + 1])
        k = keep[sl]
        yield world[vo[i]:vo[i + 1]], nw[sl][k], d[sl][k], float(volumes[i])


def _edges(lo: float, hi: float, origin: float, cell: float) -> np.ndarray:
    k0 = math.floor((lo - origin) / cell) - 1
    k1 = math.ceil((hi - origin) / cell) + 1
    return origin + cell * np.arange(k0, k1 + 1)


def _row_edges(frac_row: np.ndarray, xc: np.ndarray, cell: float, threshold: float):
    """Outermost crossings of ``threshold`` (linear between centres); (nan, nan) if none."""
    above = np.flatnonzero(frac_row >= threshold)
    if above.size == 0:
        return math.nan, math.nan
    i, j = above[0], above[-1]
    if i == 0:
        left = xc[0] - 0.5 * cell
    else:
        f0, f1 = frac_row[i - 1], frac_row[i]
        left = xc[i - 1] + (threshold - f0) / (f1 - f0) * cell
    if j == len(xc) - 1:
        right = xc[-1] + 0.5 * cell
    else:
        f0, f1 = frac_row[j], frac_row[j + 1]
        right = xc[j] + (f0 - threshold) / (f0 - f1) * cell
    return float(left), float(right)


def _integrate_row(frac_row: np.ndarray, x_edges: np.ndarray, a: float, b: float) -> float:
    """Integral over x in [a, b] of the piecewise-constant fraction row (m of ice width)."""
    if not (b > a):
        return 0.0
    overlap = np.clip(np.minimum(x_edges[1:], b) - np.maximum(x_edges[:-1], a), 0.0, None)
    return float(np.dot(frac_row, overlap))


def _interp_row(values: np.ndarray, zc: np.ndarray, z: float) -> float:
    """``values`` per row centre (ascending zc) at z, linear; NaN outside or next to a NaN."""
    if z < zc[0] or z > zc[-1]:
        return math.nan
    k = int(np.searchsorted(zc, z))
    if k == 0:
        return float(values[0])
    t = (z - zc[k - 1]) / (zc[k] - zc[k - 1])
    return float((1 - t) * values[k - 1] + t * values[k])


def _pct(achieved, target):
    if achieved is None or target is None or not math.isfinite(achieved) or target == 0:
        return None
    return 100.0 * (achieved - target) / target


def _clean(x):
    return None if x is None or not math.isfinite(x) else float(x)


def _figure(target, achieved, *, unit="m", z=None, relative=True):
    out = dict(target=_clean(target), achieved=_clean(achieved), unit=unit)
    if relative:
        out["error_pct"] = _clean(_pct(achieved, target)) if achieved is not None else None
    else:
        out["error"] = _clean(achieved - target) if achieved is not None else None
    if z is not None:
        out["z"] = float(z)
    return out


@dataclass
class _Grid:
    """The sampling grid of :func:`measure_profile`: edges and centres (m) in x, y, z."""

    cell: float
    x_edges: np.ndarray
    y_edges: np.ndarray
    z_edges: np.ndarray

    def __post_init__(self):
        self.xc = 0.5 * (self.x_edges[1:] + self.x_edges[:-1])
        self.yc = 0.5 * (self.y_edges[1:] + self.y_edges[:-1])
        self.zc = 0.5 * (self.z_edges[1:] + self.z_edges[:-1])


def _grid(pieces, cx: float, z_u: float, cell: float) -> _Grid:
    """The grid over the pieces' extent, aligned on center_x, y = 0 and the ice underside."""
    allv = np.concatenate([p[0] for p in pieces])
    lo, hi = allv.min(axis=0), allv.max(axis=0)
    g = _Grid(cell, _edges(lo[0], hi[0], cx, cell), _edges(lo[1], hi[1], 0.0, cell),
              _edges(lo[2], hi[2], z_u, cell))
    nx, ny, nz = len(g.xc), len(g.yc), len(g.zc)
    if nx * ny > 5e7 or nx * nz > 5e7:
        raise ValueError(f"measure_profile: cell {cell:g} m is too small for the ridge's extent "
                         f"({hi[0] - lo[0]:.3g} x {hi[1] - lo[1]:.3g} x {hi[2] - lo[2]:.3g} m: "
                         f"{nx} x {ny} x {nz} cells)")
    return g


def _target_bottom(ridge, xc: np.ndarray, z_u: float) -> np.ndarray:
    """The target trapezoid's bottom z in each x column (+inf outside it): exact in z."""
    H, cx = float(ridge.keel_height), float(ridge.center_x)
    dx = np.abs(xc - cx)
    W, kw = float(ridge.width_waterline), float(ridge.keel_width)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth_side = np.where(W > kw, (0.5 * W - dx) * H / (0.5 * (W - kw)), H)
    target_lo = np.where(dx <= 0.5 * kw, -H, -np.minimum(depth_side, H))
    return np.where(dx <= keel.half_width_at(ridge, z_u), np.minimum(target_lo, z_u), np.inf)


def _sample(pieces, g: _Grid, target_lo: np.ndarray, z_u: float):
    """Each convex piece's exact z intervals in the grid's (x, y) columns: (ice length per
    (x, z) cell summed over y (m), z of the deepest ice per (x, y) column, ice volume m^3,
    piece volume m^3, ice volume inside the target m^3)."""
    cell, x_edges, y_edges, z_edges = g.cell, g.x_edges, g.y_edges, g.z_edges
    xc, yc = g.xc, g.yc
    nx, ny, nz = len(xc), len(yc), len(g.zc)
    ice_xz = np.zeros((nx, nz))            # ice length (m) summed over y columns
    bottom = np.full((nx, ny), np.inf)     # z of the deepest ice per column
    ice_volume = 0.0
    piece_volume = 0.0
    ice_target = 0.0
    for verts, n, d, volume in pieces:
        piece_volume += volume
        vlo, vhi = verts.min(axis=0), verts.max(axis=0)
        i0 = max(int(math.ceil((vlo[0] - x_edges[0]) / cell - 0.5)), 0)
        i1 = min(int(math.floor((vhi[0] - x_edges[0]) / cell - 0.5)), nx - 1) + 1
        j0 = max(int(math.ceil((vlo[1] - y_edges[0]) / cell - 0.5)), 0)
        j1 = min(int(math.floor((vhi[1] - y_edges[0]) / cell - 0.5)), ny - 1) + 1
        if i1 <= i0 or j1 <= j0:
            continue            # thinner than a cell in x or y: no column centre inside
        X, Y = xc[i0:i1], yc[j0:j1]
        s = d[:, None, None] - n[:, 0, None, None] * X[None, :, None] \
            - n[:, 1, None, None] * Y[None, None, :]            # (faces, columns x, y)
        nzs = n[:, 2]
        up, down, vert = nzs > _VERTICAL, nzs < -_VERTICAL, np.abs(nzs) <= _VERTICAL
        if not (up.any() and down.any()):
            continue            # not a closed solid (no top or no bottom face)
        z_hi = np.min(s[up] / nzs[up, None, None], axis=0)
        z_lo = np.max(s[down] / nzs[down, None, None], axis=0)
        ok = z_hi > z_lo
        if vert.any():
            ok &= np.all(s[vert] >= -1e-12, axis=0)
        if not ok.any():
            continue
        length = np.where(ok, z_hi - z_lo, 0.0)
        ice_volume += float(length.sum()) * cell * cell
        inside_target = np.minimum(z_hi, z_u) - np.maximum(z_lo, target_lo[i0:i1, None])
        ice_target += float(np.sum(np.where(ok, np.clip(inside_target, 0.0, None), 0.0))) \
            * cell * cell
        sub = bottom[i0:i1, j0:j1]
        np.minimum(sub, np.where(ok, z_lo, np.inf), out=sub)
        k0 = max(int(np.searchsorted(z_edges, vlo[2], side="right")) - 1, 0)
        k1 = min(int(np.searchsorted(z_edges, vhi[2], side="left")), nz)
        top, bot = z_edges[k0 + 1:k1 + 1], z_edges[k0:k1]
        cover = np.clip(np.minimum(np.where(ok, z_hi, -np.inf)[..., None], top)
                        - np.maximum(z_lo[..., None], bot), 0.0, None)
        ice_xz[i0:i1, k0:k1] += cover.sum(axis=1)
    return ice_xz, bottom, ice_volume, piece_volume, ice_target


def _keel_depth_bins(deepest, g: _Grid, cx, half_strip, L, y_bin, z_u) -> np.ndarray:
    """The deepest ice (m) per y-bin of the central strip, the bins within one bin of an end
    wall left out (all of the ridge when it is shorter than three bins)."""
    central = np.abs(g.xc - cx) <= half_strip
    bin_edges = np.arange(0.0, L + 0.5 * y_bin, y_bin)
    depth_bins = []
    for a, c in zip(bin_edges[:-1], bin_edges[1:]):
        if a < y_bin - 1e-12 or c > L - y_bin + 1e-12:
            continue            # within one bin of an end wall
        in_bin = (g.yc >= a) & (g.yc < c)
        block = deepest[np.ix_(central, in_bin)]
        depth_bins.append(float(np.nanmax(block)) if np.isfinite(block).any() else -z_u)
    depth_bins = np.array(depth_bins)
    if depth_bins.size == 0:    # a ridge shorter than three bins: all of it
        block = deepest[central]
        depth_bins = np.array([float(np.nanmax(block)) if np.isfinite(block).any() else -z_u])
    return depth_bins


def _depth_bands(fraction, g: _Grid, ridge, z_u: float):
    """[depth top, depth bottom, ice fraction inside the target's width] in bands
    max(2 cm, keel_height/15) deep from the ice underside to the keel bottom."""
    H, cx = float(ridge.keel_height), float(ridge.center_x)
    band = max(0.02, H / 15.0)
    by_depth = []
    d0 = -z_u
    while d0 < H - 1e-9:
        d1 = min(d0 + band, H)
        ice_b = area_b = 0.0
        for k in range(len(g.zc)):
            h = min(g.z_edges[k + 1], -d0) - max(g.z_edges[k], -d1)
            if h <= 0:
                continue
            hw = keel.half_width_at(ridge, float(g.zc[k]))
            ice_b += _integrate_row(fraction[:, k], g.x_edges, cx - hw, cx + hw) * h
            area_b += 2 * hw * h
        by_depth.append([round(d0, 6), round(d1, 6),
                         _clean(ice_b / area_b) if area_b > 0 else None])
        d0 = d1
    return by_depth


@dataclass
class _Envelope:
    """The built envelope of :func:`measure_profile`: per z row its left and right edges (m,
    NaN: no width), widths (m, 0: none), and which rows lie under the ice underside."""

    left: np.ndarray
    right: np.ndarray
    width_rows: np.ndarray
    under: np.ndarray

    @property
    def rows(self) -> np.ndarray:
        """Row indices under the ice underside that have a width."""
        return np.flatnonzero(self.under & np.isfinite(self.left))

    @property
    def top_row(self) -> int:
        """Index of the first row under the ice underside (0 when none is)."""
        under = np.flatnonzero(self.under)
        return int(under[-1]) if under.size else 0


def _envelope(fraction, g: _Grid, z_u: float, tau: float) -> _Envelope:
    nz = len(g.zc)
    left = np.full(nz, np.nan)
    right = np.full(nz, np.nan)
    under = g.zc < z_u
    for k in np.flatnonzero(under):
        left[k], right[k] = _row_edges(fraction[:, k], g.xc, g.cell, tau)
    return _Envelope(left, right, np.where(np.isfinite(left), right - left, 0.0), under)


def _widths(env: _Envelope, g: _Grid, target_half, H: float, z_u: float,
            rubble_thickness: float) -> dict:
    """The widths at the ice underside (the top layer's middle), at the first row under it and
    at 1/4, 1/2, 3/4 target depth (module docstring)."""
    k_top = env.top_row
    z_top_row = float(g.zc[k_top])
    widths = {"width_first_row": _figure(2 * target_half(z_top_row), env.width_rows[k_top],
                                         z=z_top_row)}
    depths = (("width_ice_underside", min(z_u - 0.5 * rubble_thickness, z_top_row)),
              ("width_quarter_depth", -0.25 * H), ("width_half_depth", -0.5 * H),
              ("width_three_quarter_depth", -0.75 * H))
    for name, z in depths:
        w = _interp_row(env.width_rows, g.zc, z)
        widths[name] = _figure(2 * target_half(z), 0.0 if not math.isfinite(w) else w, z=z)
    return widths


def _rms_half_width(env: _Envelope, g: _Grid, target_half, H: float, z_u: float):
    """(RMS of built - target half-width over the rows from z_u down to the deeper of the
    built bottom and -H (m), the built bottom row's z)."""
    rows_env = env.rows
    built_bottom = float(g.zc[rows_env[0]]) if rows_env.size else z_u
    z_low = min(built_bottom, -H)
    rows_rms = np.flatnonzero(env.under & (g.zc >= z_low - 0.5 * g.cell))
    diff = [0.5 * env.width_rows[k] - target_half(float(g.zc[k])) for k in rows_rms]
    return (math.sqrt(float(np.mean(np.square(diff)))) if diff else math.nan), built_bottom


def _built_half_outline(env: _Envelope, g: _Grid) -> np.ndarray:
    """(n, 2) points (half-width m, z m) of the built half-section's staircase: every row from
    the first under the ice underside down to the lowest with a width, each a vertical step of
    its half-width over its height, then the lowest row's lower edge in to the axis."""
    rows = np.arange(env.top_row, int(env.rows[0]) - 1, -1)
    half = 0.5 * env.width_rows[rows]
    points = np.empty((2 * rows.size + 1, 2))
    points[0:-1:2, 0] = half
    points[1:-1:2, 0] = half
    points[0:-1:2, 1] = g.z_edges[rows + 1]
    points[1:-1:2, 1] = g.z_edges[rows]
    points[-1] = (0.0, g.z_edges[rows[-1]])
    return points


def _samples(points: np.ndarray, spacing: float):
    """Midpoints (m, 2) and lengths (m,) of the pieces of a polyline cut into ~``spacing``."""
    a, b = points[:-1], points[1:]
    lengths = np.hypot(*(b - a).T)
    counts = np.maximum(np.ceil(lengths / spacing).astype(int), 1)
    seg = np.repeat(np.arange(len(a)), counts)
    start = np.cumsum(counts) - counts
    t = (np.arange(counts.sum()) - np.repeat(start, counts) + 0.5) / counts[seg]
    return a[seg] + t[:, None] * (b - a)[seg], (lengths / counts)[seg]


def _distance_to_polyline(p: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(m,) distance of each point of ``p`` (m, 2) to the polyline ``points`` (n, 2)."""
    a, d = points[:-1], np.diff(points, axis=0)
    dd = np.einsum("ij,ij->i", d, d)
    d, a, dd = d[dd > 0], a[dd > 0], dd[dd > 0]
    rel = p[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("mnj,nj->mn", rel, d) / dd, 0.0, 1.0)
    gap = rel - t[:, :, None] * d[None, :, :]
    return np.sqrt(np.min(np.einsum("mnj,mnj->mn", gap, gap), axis=1))


def _rms_outline_distance(built: np.ndarray, target: np.ndarray, spacing: float) -> float:
    """Symmetric RMS distance (m) between two polylines, each sampled every ~``spacing``."""
    total, weight = 0.0, 0.0
    for one, other in ((built, target), (target, built)):
        mid, length = _samples(one, spacing)
        total += float(np.dot(length, _distance_to_polyline(mid, other) ** 2))
        weight += float(length.sum())
    return math.sqrt(total / weight)


def _rms_shape(env: _Envelope, g: _Grid, ridge, z_u: float) -> float:
    """RMS distance (m) of the built half-section's outline from the target's (module docstring)."""
    if not env.rows.size:
        return math.nan
    H = float(ridge.keel_height)
    target = np.array([(keel.half_width_at(ridge, z_u), z_u),
                       (0.5 * float(ridge.keel_width), -H), (0.0, -H)])
    return _rms_outline_distance(_built_half_outline(env, g), target, g.cell / 8.0)


def measure_profile(bodies, ridge, water_density: float, *, cell: float | None = None,
                    y_bin: float | None = None, central_half_width: float | None = None,
                    threshold: float | None = None) -> ProfileMeasurement:
    """The achieved profile of the pieces in ``bodies`` against ``ridge``'s target (module
    docstring). ``bodies``: a :class:`dem_core.io.ridgefile.RidgeData` or a mapping with its arrays
    ``position`` (n, 3), ``quaternion`` (n, 4; w, x, y, z), ``vertices`` (body frame),
    ``vert_offset``, ``triangles`` (outward, global vertex indices), ``tri_offset``.
    ``ridge``: a :class:`dem_core.config.scene.RidgeParams` (or anything with its attributes).
    ``cell`` m: grid cell (default 5 mm; keel_height/200 for keels deeper than 1 m, so a
    full-scale ridge's maps stay small); ``y_bin`` m: bins of the keel depth (default 5 cm, at
    least 10 cells); ``central_half_width`` m: the strip of the keel depth (default
    max(keel_width/2, 0.1 m)); ``threshold``: the ice fraction that bounds the built envelope
    (default (1 - void_fraction)/2).
    Returns a :class:`ProfileMeasurement`."""
    H = float(ridge.keel_height)
    if cell is None:
        cell = max(0.005, H / 200.0)
    if y_bin is None:
        y_bin = max(0.05, 10.0 * cell)
    if not (cell > 0 and math.isfinite(cell)):
        raise ValueError(f"measure_profile: cell must be > 0 m, got {cell!r}")
    if not (y_bin >= cell and math.isfinite(y_bin)):
        raise ValueError(f"measure_profile: y_bin must be >= cell ({cell} m), got {y_bin!r}")
    b = _bodies(bodies)
    n_pieces = len(b["vert_offset"]) - 1
    if n_pieces < 1:
        raise ValueError("measure_profile: no pieces")
    cx, L = float(ridge.center_x), float(ridge.length)
    z_u = keel.level_ice_underside(ridge, water_density)
    solid = 1.0 - float(ridge.void_fraction)
    tau = 0.5 * solid if threshold is None else float(threshold)
    half_strip = (max(0.5 * float(ridge.keel_width), 0.1) if central_half_width is None
                  else float(central_half_width))

    pieces = list(_pieces(b))
    g = _grid(pieces, cx, z_u, cell)
    ice_xz, bottom, ice_volume, piece_volume, ice_target = _sample(
        pieces, g, _target_bottom(ridge, g.xc, z_u), z_u)
    fraction = ice_xz / L   # (ice_xz cell^2: the ice in an (x, z) cell) / (its volume cell^2 L)
    deepest = np.where(np.isfinite(bottom), -bottom, np.nan)
    depth_bins = _keel_depth_bins(deepest, g, cx, half_strip, L, y_bin, z_u)
    keel_depth = float(np.percentile(depth_bins, 95))

    def target_half(z):
        return keel.half_width_at(ridge, z) if -H <= z <= z_u + 1e-12 else 0.0

    env = _envelope(fraction, g, z_u, tau)
    widths = _widths(env, g, target_half, H, z_u, float(ridge.rubble_thickness))

    # -- porosities
    rows_env = env.rows
    ice_env = sum(_integrate_row(fraction[:, k], g.x_edges, env.left[k], env.right[k])
                  for k in rows_env)
    area_env = float(np.sum(env.width_rows[rows_env]))
    ice_env *= cell * L
    vol_env = area_env * cell * L
    porosity_env = 1.0 - ice_env / vol_env if vol_env > 0 else math.nan
    ice_total = float(fraction.sum()) * cell * cell * L
    target_volume = keel.rubble_profile_volume(ridge, water_density)
    porosity_target = 1.0 - ice_target / target_volume

    # -- centre offsets
    col_ice = fraction.sum(axis=1)
    centroid = float(np.dot(col_ice, g.xc) / col_ice.sum()) if col_ice.sum() > 0 else math.nan
    mid_half = _interp_row(0.5 * (env.left + env.right), g.zc, -0.5 * H)

    rms_half, built_bottom = _rms_half_width(env, g, target_half, H, z_u)
    rms = _rms_shape(env, g, ridge, z_u)
    deepest_ice = float(np.nanmax(deepest)) if np.isfinite(deepest).any() else -z_u
    below = np.clip(np.minimum(g.z_edges[1:], -H) - g.z_edges[:-1], 0.0, cell) / cell
    ice_below = float(np.dot(fraction.sum(axis=0), below)) * cell * cell * L

    report = dict(
        method=("vertices: exact z intervals of each convex piece in (x, y) columns of a "
                f"{cell * 1000:g} mm grid; y-averaged fraction map; dem_core.ridge.measure"),
        cell=cell, y_bin=y_bin, central_half_width=half_strip, threshold=tau,
        n_pieces=n_pieces, center_x=cx, ridge_length=L, ice_underside_z=z_u,
        target_keel_depth=H, target_void_fraction=float(ridge.void_fraction),
        keel_depth=_figure(H, keel_depth),
        keel_depth_mean=_clean(float(np.mean(depth_bins))),
        keel_depth_max=_clean(float(np.max(depth_bins))),
        keel_depth_bins=int(depth_bins.size),
        deepest_ice=_clean(deepest_ice),
        **widths,
        porosity_envelope=_figure(ridge.void_fraction, porosity_env, unit="-"),
        porosity_target=_figure(ridge.void_fraction, porosity_target, unit="-"),
        centre_offset_centroid=_figure(0.0, centroid - cx, relative=False),
        centre_offset_half_depth=_figure(0.0, mid_half - cx if math.isfinite(mid_half)
                                         else None, relative=False),
        rms_shape_error=dict(target=0.0, achieved=_clean(100.0 * rms / H), unit="% keel"),
        rms_half_width_error=dict(target=0.0, achieved=_clean(100.0 * rms_half / H),
                                  unit="% keel"),
        envelope_bottom_depth=_clean(-built_bottom + 0.5 * cell) if rows_env.size else None,
        ice_volume=ice_volume, piece_volume=piece_volume,
        ice_volume_error_pct=_clean(_pct(ice_volume, piece_volume)),
        ice_in_envelope=ice_env, ice_outside_envelope_pct=_clean(
            100.0 * (1.0 - ice_env / ice_total) if ice_total > 0 else None),
        target_profile_volume=target_volume, ice_in_target=ice_target,
        ice_below_keel_pct=_clean(100.0 * ice_below / ice_total if ice_total > 0 else None),
        fraction_in_target_by_depth=_depth_bands(fraction, g, ridge, z_u),
    )
    report["warnings"] = profile_warnings(report)
    maps = ProfileMaps(cell=cell, x_edges=g.x_edges, y_edges=g.y_edges, z_edges=g.z_edges,
                       fraction_xz=fraction, deepest_xy=deepest, row_left=env.left,
                       row_right=env.right)
    return ProfileMeasurement(report=report, maps=maps)


def measure_ridge(ridge_data, scene, **kwargs) -> ProfileMeasurement:
    """:func:`measure_profile` of a ridge file's bodies against ``scene``'s ridge."""
    return measure_profile(ridge_data, scene.ridge, scene.water.density, **kwargs)


_ROWS = (("keel depth (P95)", "keel_depth"),
         ("width under ice (t/2)", "width_ice_underside"),
         ("width at 1/4 depth", "width_quarter_depth"),
         ("width at 1/2 depth", "width_half_depth"),
         ("width at 3/4 depth", "width_three_quarter_depth"),
         ("porosity in envelope", "porosity_envelope"),
         ("porosity in target", "porosity_target"),
         ("centre offset (centroid)", "centre_offset_centroid"),
         ("centre offset (1/2 depth)", "centre_offset_half_depth"),
         ("RMS shape error", "rms_shape_error"))


def profile_warnings(report: dict) -> list[str]:
    """The figures of ``report`` off by more than the tolerances (module docstring)."""
    out = []
    for label, key in _ROWS:
        fig = report.get(key) or {}
        got = fig.get("achieved")
        if key.startswith("centre"):
            if got is None or abs(got) > CENTRE_TOLERANCE:
                out.append(f"{label} {'none' if got is None else f'{100 * got:+.1f} cm'}")
        elif key == "rms_shape_error":
            if got is None or got > TOLERANCE_PCT:
                out.append(f"{label} {'none' if got is None else f'{got:.1f} %'} of keel height")
        else:
            err = fig.get("error_pct")
            if err is None or abs(err) > TOLERANCE_PCT:
                out.append(f"{label} {'none' if err is None else f'{err:+.1f} %'}")
    err = report.get("ice_volume_error_pct")
    if err is None or abs(err) > VOLUME_TOLERANCE_PCT:
        out.append(f"measured ice volume {'none' if err is None else f'{err:+.2f} %'} from the "
                   "pieces' volumes")
    return out


def _cell(value, unit):
    if value is None:
        return "-"
    if unit == "m":
        return f"{value:.4f} m"
    if unit == "-":
        return f"{value:.4f}"
    return f"{value:.2f} %"


def format_profile_report(report: dict, title: str | None = None) -> str:
    """The report as a table quantity / target / achieved / error % and a ``WARNING: ...``
    line listing the figures off by more than 5 % (2 cm for the centre), if any."""
    lines = []
    if title:
        lines.append(title)
    lines.append(f"{'quantity':27s} {'target':>11s} {'achieved':>11s} {'error %':>9s}")
    for label, key in _ROWS:
        fig = report.get(key) or {}
        unit = fig.get("unit", "m")
        if "error" in fig:       # centre offsets: the error is the offset itself, in cm
            err = fig["error"]
            err_s = "-" if err is None else f"{100 * err:+.1f} cm"
        else:
            err = fig.get("error_pct")
            err_s = "-" if err is None else f"{err:+.1f}"
        lines.append(f"{label:27s} {_cell(fig.get('target'), unit):>11s} "
                     f"{_cell(fig.get('achieved'), unit):>11s} {err_s:>9s}")
    def num(key, fmt):
        value = report.get(key)
        return "-" if value is None else format(value, fmt)
    lines.append(f"keel depth over {report['keel_depth_bins']} y-bins of "
                 f"{100 * report['y_bin']:g} cm, |x - center_x| <= "
                 f"{report['central_half_width']:.3g} m: mean {num('keel_depth_mean', '.4f')} m, "
                 f"max {num('keel_depth_max', '.4f')} m; envelope: ice fraction >= "
                 f"{report['threshold']:.3g}")
    err = report.get("ice_volume_error_pct")
    lines.append(f"ice volume {num('ice_volume', '.5g')} m^3 measured, "
                 f"{num('piece_volume', '.5g')} m^3 in the pieces"
                 + (f" ({err:+.2f} %)" if err is not None else "")
                 + f"; {num('ice_outside_envelope_pct', '.1f')} % of it outside the envelope, "
                 f"{num('ice_below_keel_pct', '.1f')} % below the target keel")
    row = report.get("width_first_row") or {}
    if row.get("error_pct") is not None:
        lines.append(f"width under ice read at the top layer's middle, z = "
                     f"{report['width_ice_underside']['z']:.4f} m; in the first row under the "
                     f"ice ({row['z']:.4f} m): {row['error_pct']:+.1f} %")
    half = (report.get("rms_half_width_error") or {}).get("achieved")
    if half is not None:
        lines.append(f"RMS shape error as the outline's normal distance; by horizontal half-width "
                     f"misses per row: {half:.1f} % of keel height")
    bands = [f"{100 * a:.1f}-{100 * b:.1f} cm {f:.2f}" for a, b, f in
             report.get("fraction_in_target_by_depth", []) if f is not None]
    if bands:
        lines.append("ice fraction in the target width by depth: " + ", ".join(bands))
    warnings = report.get("warnings", profile_warnings(report))
    if warnings:
        lines.append("WARNING: off by more than 5 % (centre: 2 cm): " + "; ".join(warnings))
    return "\n".join(lines)
