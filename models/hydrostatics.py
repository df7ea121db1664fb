"""Hydrostatic table of a ship hull (source study §2.5, §4.3): buoyancy force and restoring moments
precomputed over (CG heave z, pitch, roll) by clipping the hull at the waterline, interpolated during
the run by a tensor-product cubic spline.

Clipping: every convex part, placed in the world frame by the pose (Tait–Bryan z-y-x, roll about x,
pitch about y with bow down positive, yaw about z — the RIGID_BODY_STATE convention), is cut by the
half-space z <= 0.  The submerged volume and its first moment are sums of signed tetrahedra
from a point on the waterplane over the clipped outward triangles; the cap (the waterplane section)
lies in z = 0 and so contributes nothing.  Yaw only turns the result about the vertical, so the
table is built at yaw 0 and the moments are rotated by yaw on evaluation.

Stored per grid node: submerged volume V [m³] and its first moments S_x, S_y [m⁴] about the CG's
vertical line (world axes).  Buoyancy Fz = ρ g V; moment about the CG = r_B × F, i.e.
Mx = ρ g S_y, My = -ρ g S_x, Mz = 0 (world axes).  ρ and g are applied on evaluation.
"""
from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dem_core.io.atomic import atomic_path
from models.component import RIGID_BODY_STATE, WRENCH, Component, Parameter, Port
from models.hull import Hull, HullPart, default_hull_dir, load_hull

TABLE_FORMAT = "ridge-hydrostatic-table"
TABLE_VERSION = 1
G_DEFAULT = 9.81  # m/s², as in models.level_ice

#: Default grid of the Table 9 table: CG z [m], pitch and roll [rad].
DEFAULT_Z_GRID = np.linspace(-0.40, 0.16, 29)
DEFAULT_PITCH_GRID = np.radians(np.linspace(-8.0, 8.0, 33))
DEFAULT_ROLL_GRID = np.radians(np.linspace(-10.0, 10.0, 21))


def rotation_matrix(roll: float, pitch: float, yaw: float = 0.0) -> np.ndarray:
    """Body-to-world rotation R = Rz(yaw) Ry(pitch) Rx(roll) [rad]."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _clipped_polygons(tri_world: np.ndarray) -> np.ndarray:
    """Clip triangles (..., 3, 3) to z <= 0. Returns (..., 6, 3): the clipped polygon's vertices in
    order, empty slots filled with a repeat of a neighbouring vertex (degenerate, zero area); rows with
    nothing submerged are all zeros."""
    v = tri_world
    w = np.roll(v, -1, axis=-2)  # edge ends
    dv = v[..., 2]
    dw = w[..., 2]
    inside_v = dv <= 0.0
    crossing = inside_v != (dw <= 0.0)
    denom = np.where(crossing, dv - dw, 1.0)
    t = np.where(crossing, dv / denom, 0.0)
    cut = v + t[..., None] * (w - v)
    slots = np.stack([v, cut], axis=-2).reshape(v.shape[:-2] + (6, 3))
    valid = np.stack([inside_v, crossing], axis=-1).reshape(v.shape[:-2] + (6,))
    idx = np.where(valid, np.arange(6), -1)
    idx = np.maximum.accumulate(idx, axis=-1)
    last = idx[..., -1:]
    idx = np.where(idx < 0, last, idx)
    empty = last[..., 0] < 0
    idx = np.where(idx < 0, 0, idx)
    poly = np.take_along_axis(slots, idx[..., None], axis=-2)
    poly[empty] = 0.0
    return poly


def _submerged_moments(tri_world: np.ndarray):
    """Submerged volume (...) [m³] and first moment (..., 3) [m⁴] of closed meshes given as triangles
    (..., T, 3, 3) in world coordinates whose origin lies on the waterplane z = 0."""
    poly = _clipped_polygons(tri_world)
    q0 = poly[..., 0:1, :]
    qa = poly[..., 1:5, :]
    qb = poly[..., 2:6, :]
    vol6 = np.einsum("...k,...k->...", np.broadcast_to(q0, qa.shape), np.cross(qa, qb))
    volume = vol6.sum(axis=(-1, -2)) / 6.0
    moment = (vol6[..., None] * (q0 + qa + qb)).sum(axis=(-2, -3)) / 24.0
    return volume, moment


def _hull_triangles_body(hull: Hull) -> np.ndarray:
    verts, tris, _ = hull.hydrostatic_hull.concatenated()
    return verts[tris]  # (T, 3, 3) body frame


def submerged_properties(hull: Hull, z: float, pitch: float, roll: float, yaw: float = 0.0):
    """Exact submerged volume [m³] and centre of buoyancy (world axes, x and y relative to the CG,
    z absolute; NaN when dry) of ``hull`` with its CG at height ``z`` [m]."""
    tri = _hull_triangles_body(hull) @ rotation_matrix(roll, pitch, yaw).T
    tri[..., 2] += z
    volume, moment = _submerged_moments(tri)
    centroid = moment / volume if volume > 0 else np.full(3, np.nan)
    return float(volume), centroid


def internal_face_mask(hull: Hull, tol: float = 1e-7) -> np.ndarray:
    """True for each triangle (in :meth:`Hull.concatenated` order) lying on another part's boundary
    with opposite normal: a face shared between parts, not wetted.  The test uses the triangle's
    centroid, so it is exact for parts that meet face to face (as the shipped hull does)."""
    verts, tris, owner = hull.concatenated()
    if len(hull.parts) == 1:
        return np.zeros(len(tris), dtype=bool)
    tri = verts[tris]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    centre = tri.mean(axis=1)
    scale = float(np.ptp(verts, axis=0).max())
    internal = np.zeros(len(tris), dtype=bool)
    for j in range(len(hull.parts)):
        mine = owner == j
        d = np.einsum("ij,ij->i", normal[mine], tri[mine, 0])
        # centre inside or on part j (all its face planes), and on a face of j with opposite normal
        signed = centre @ normal[mine].T - d[None, :]
        inside = (signed <= tol * scale).all(axis=1)
        on_opposite = ((np.abs(signed) <= tol * scale) & (normal @ normal[mine].T < -1 + 1e-9)).any(axis=1)
        internal |= inside & on_opposite & (owner != j)
    return internal


def wetted_surface(hull: Hull, z: float, pitch: float = 0.0, roll: float = 0.0) -> float:
    """Wetted hull surface [m²] (area of the outer hull surface below z = 0; faces shared between
    parts excluded; a mesh hull's own mesh), CG at height ``z`` [m]; for the ITTC-1957
    friction resistance."""
    hull = hull.hydrostatic_hull
    tri = _hull_triangles_body(hull) @ rotation_matrix(roll, pitch).T
    tri[..., 2] += z
    poly = _clipped_polygons(tri)
    q0 = poly[:, 0:1, :]
    vec = np.cross(poly[:, 1:5, :] - q0, poly[:, 2:6, :] - q0).sum(axis=1) / 2.0
    area = np.linalg.norm(vec, axis=1)
    return float(area[~internal_face_mask(hull)].sum())


class HydrostaticTable:
    """Submerged volume and first moments over a (z, pitch, roll) grid, with cubic-spline lookup.

    ``z`` is the CG height [m] (world, waterline 0), ``pitch``/``roll`` [rad]; all grids strictly
    increasing.  The spline is cubic along axes with >= 4 nodes (not-a-knot), of degree n-1 along
    axes with n < 4 nodes; an axis with a single node (e.g. roll = [0]) means the table holds only
    that angle, and any other angle is clipped exactly.  ``volume`` [m³], ``moment_x``/``moment_y`` [m⁴] have shape
    (nz, npitch, nroll).  The hull geometry is stored too, so points outside the grid are clipped
    exactly instead of extrapolated.
    """

    def __init__(self, z, pitch, roll, volume, moment_x, moment_y, hull: Hull):
        self.z = np.asarray(z, dtype=float)
        self.pitch = np.asarray(pitch, dtype=float)
        self.roll = np.asarray(roll, dtype=float)
        for name, grid in (("z", self.z), ("pitch", self.pitch), ("roll", self.roll)):
            if grid.ndim != 1 or len(grid) < 1 or not np.all(np.isfinite(grid)) \
                    or not np.all(np.diff(grid) > 0):
                raise ValueError(f"hydrostatic table grid {name!r} must be finite and strictly "
                                 f"increasing, got {grid!r}")
        if len(self.z) < 2:
            raise ValueError(f"hydrostatic table grid 'z' needs >= 2 nodes, got {self.z!r}")
        shape = (len(self.z), len(self.pitch), len(self.roll))
        self.volume = np.asarray(volume, dtype=float).reshape(shape)
        self.moment_x = np.asarray(moment_x, dtype=float).reshape(shape)
        self.moment_y = np.asarray(moment_y, dtype=float).reshape(shape)
        self.hull = hull
        self._spline = None
        self._tri_body = None

    # -- construction ----------------------------------------------------------------------
    @classmethod
    def build(cls, hull: Hull, z_grid=None, pitch_grid=None, roll_grid=None) -> "HydrostaticTable":
        """Clip ``hull`` at every grid node (defaults: the Table 9 grid). A mesh hull
        (:attr:`Hull.mesh`) is clipped as its mesh, not as its convex parts."""
        hull = hull.hydrostatic_hull
        z = np.asarray(DEFAULT_Z_GRID if z_grid is None else z_grid, dtype=float)
        pitch = np.asarray(DEFAULT_PITCH_GRID if pitch_grid is None else pitch_grid, dtype=float)
        roll = np.asarray(DEFAULT_ROLL_GRID if roll_grid is None else roll_grid, dtype=float)
        tri_body = _hull_triangles_body(hull)
        shape = (len(z), len(pitch), len(roll))
        volume = np.zeros(shape)
        mom = np.zeros(shape + (3,))
        for j, p in enumerate(pitch):
            for k, r in enumerate(roll):
                tri = tri_body @ rotation_matrix(r, p).T  # (T, 3, 3)
                batch = np.broadcast_to(tri, (len(z),) + tri.shape).copy()
                batch[..., 2] += z[:, None, None]
                v, m = _submerged_moments(batch)
                volume[:, j, k] = v
                mom[:, j, k] = m
        return cls(z, pitch, roll, volume, mom[..., 0], mom[..., 1], hull)

    @property
    def key(self) -> str:
        """:func:`table_key` of this table's hull and grid (what it was built from)."""
        return table_key(self.hull, self.z, self.pitch, self.roll)

    # -- files -----------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write a versioned ``.npz`` (no pickles), atomically."""
        verts, tris, owner = self.hull.concatenated()
        path = Path(path)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(
                f, format=np.array(TABLE_FORMAT), version=np.array(TABLE_VERSION),
                z=self.z, pitch=self.pitch, roll=self.roll, volume=self.volume,
                moment_x=self.moment_x, moment_y=self.moment_y, hull_vertices=verts,
                hull_triangles=tris, hull_triangle_part=owner,
                hull_part_vertex_count=np.array([len(p.vertices) for p in self.hull.parts]),
                hull_part_names=np.array([p.name for p in self.hull.parts]))
        return path

    @classmethod
    def load(cls, path: str | Path) -> "HydrostaticTable":
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"hydrostatic table file {path} not found")
        try:
            data = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise ValueError(f"hydrostatic table file {path}: not a readable .npz ({exc})") from None
        with data:
            if "format" not in data or str(data["format"]) != TABLE_FORMAT:
                raise ValueError(f"hydrostatic table file {path}: not a {TABLE_FORMAT} file")
            if int(data["version"]) != TABLE_VERSION:
                raise ValueError(f"hydrostatic table file {path}: version {int(data['version'])}, "
                                 f"this code reads version {TABLE_VERSION}")
            verts = data["hull_vertices"]
            tris = data["hull_triangles"]
            owner = data["hull_triangle_part"]
            counts = data["hull_part_vertex_count"]
            names = [str(n) for n in data["hull_part_names"]]
            starts = np.r_[0, np.cumsum(counts)]
            parts = [HullPart(name, verts[starts[i]:starts[i + 1]].copy(),
                              tris[owner == i] - starts[i]) for i, name in enumerate(names)]
            return cls(data["z"], data["pitch"], data["roll"], data["volume"], data["moment_x"],
                       data["moment_y"], Hull(parts, source=str(path)))

    # -- lookup ----------------------------------------------------------------------------
    def _get_spline(self):
        if self._spline is None:
            from scipy.interpolate import NdBSpline, make_interp_spline

            grids = (self.z, self.pitch, self.roll)
            self._spline_axes = [i for i, g in enumerate(grids) if len(g) > 1]
            coef = np.stack([self.volume, self.moment_x, self.moment_y], axis=-1)
            coef = coef.reshape([len(grids[i]) for i in self._spline_axes] + [3])
            knots, degrees = [], []
            for axis, i in enumerate(self._spline_axes):
                k = min(3, len(grids[i]) - 1)
                spl = make_interp_spline(grids[i], coef, k=k, axis=axis)  # not-a-knot cubic
                coef = np.moveaxis(spl.c, 0, axis)  # BSpline keeps the axis first
                knots.append(spl.t)
                degrees.append(k)
            self._spline = NdBSpline(tuple(knots), coef, tuple(degrees))
        return self._spline

    def in_range(self, z: float, pitch: float, roll: float) -> bool:
        return (self.z[0] <= z <= self.z[-1] and self.pitch[0] <= pitch <= self.pitch[-1]
                and self.roll[0] <= roll <= self.roll[-1])

    def exact(self, z: float, pitch: float, roll: float) -> tuple[float, float, float]:
        """(V, S_x, S_y) by clipping the stored hull (no interpolation)."""
        if self._tri_body is None:
            self._tri_body = _hull_triangles_body(self.hull)
        tri = self._tri_body @ rotation_matrix(roll, pitch).T
        tri[..., 2] += z
        v, m = _submerged_moments(tri)
        return float(v), float(m[0]), float(m[1])

    def volume_moments(self, z: float, pitch: float, roll: float) -> tuple[float, float, float]:
        """(V [m³], S_x, S_y [m⁴]) at yaw 0: spline inside the grid, exact clipping outside."""
        if not (math.isfinite(z) and math.isfinite(pitch) and math.isfinite(roll)):
            raise ValueError(f"hydrostatics: pose must be finite, got z={z}, pitch={pitch}, roll={roll}")
        if not self.in_range(z, pitch, roll):
            return self.exact(z, pitch, roll)
        spline = self._get_spline()
        point = np.array([z, pitch, roll])[self._spline_axes]
        v, sx, sy = spline(point)
        return float(v), float(sx), float(sy)

    def evaluate(self, z: float, pitch: float, roll: float, yaw: float = 0.0,
                 rho_water: float = 1000.0, g: float = G_DEFAULT) -> tuple[float, float, float]:
        """Buoyancy Fz [N] and moments Mx, My [N·m] about the CG, world axes."""
        v, sx, sy = self.volume_moments(z, pitch, roll)
        if yaw:
            c, s = math.cos(yaw), math.sin(yaw)
            sx, sy = c * sx - s * sy, s * sx + c * sy
        weight = rho_water * g
        return weight * v, weight * sy, -weight * sx


# --------------------------------------------------------------------------------------------
# default table (Table 9 hull), cached on disk

_DEFAULT_TABLE: HydrostaticTable | None = None


def _cache_dir() -> Path:
    return Path(os.environ.get("RIDGE_CACHE_DIR") or Path.home() / ".cache" / "ice-ridge-dem")


def default_table() -> HydrostaticTable:
    """The table of the shipped Table 9 hull on the default grid; built once and cached in
    ``$RIDGE_CACHE_DIR`` (default ``~/.cache/ice-ridge-dem``), keyed by a hash of the hull files,
    the grid and the format version (falls back to memory only when the cache is not writable)."""
    global _DEFAULT_TABLE
    if _DEFAULT_TABLE is not None:
        return _DEFAULT_TABLE
    hull_dir = default_hull_dir()
    digest = hashlib.sha256(f"{TABLE_FORMAT}{TABLE_VERSION}".encode())
    for file in sorted(hull_dir.iterdir()):
        digest.update(file.name.encode() + file.read_bytes())
    for grid in (DEFAULT_Z_GRID, DEFAULT_PITCH_GRID, DEFAULT_ROLL_GRID):
        digest.update(grid.tobytes())
    cache = _cache_dir() / f"hydrostatics_table9_{digest.hexdigest()[:16]}.npz"
    if cache.is_file():
        try:
            _DEFAULT_TABLE = HydrostaticTable.load(cache)
            return _DEFAULT_TABLE
        except ValueError:
            pass  # stale or damaged cache: rebuild
    table = HydrostaticTable.build(load_hull(hull_dir))
    try:
        table.save(cache)
    except OSError:
        pass  # an unwritable cache folder is not an error: the table stays in memory
    _DEFAULT_TABLE = table
    return table


def table_key(hull: Hull, z, pitch, roll) -> str:
    """sha256 (hex) of what a table is built from: the format version, the clipped geometry
    (:attr:`Hull.hydrostatic_hull`: vertices and triangles, body frame) and the three grids."""
    verts, tris, _ = hull.hydrostatic_hull.concatenated()
    digest = hashlib.sha256(f"{TABLE_FORMAT}{TABLE_VERSION}".encode())
    for array in (np.asarray(verts, dtype=float), np.asarray(tris, dtype=np.int64),
                  np.asarray(z, dtype=float), np.asarray(pitch, dtype=float),
                  np.asarray(roll, dtype=float)):
        arr = np.ascontiguousarray(array)
        digest.update(repr(arr.shape).encode() + arr.tobytes())
    return digest.hexdigest()


def scene_grids(ship) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(z, pitch, roll) grids [m, rad, rad] of a scene's ``[ship]`` fields: CG z over
    ``initial z +- hydrostatic_heave_range`` (ends rounded to 1e-12 m) at
    ``hydrostatic_draft_points`` nodes, pitch and roll over ``+-hydrostatic_*_range_deg`` at
    ``hydrostatic_*_points`` nodes. The defaults give the Table 9 grid (:data:`DEFAULT_Z_GRID`,
    ... for the Table 9 initial z = -0.120 m)."""
    z0, span = float(ship.initial_position[2]), float(ship.hydrostatic_heave_range)
    z = np.linspace(round(z0 - span, 12), round(z0 + span, 12), int(ship.hydrostatic_draft_points))
    grids = [z]
    for axis in ("pitch", "roll"):
        points = int(getattr(ship, f"hydrostatic_{axis}_points"))
        span = float(getattr(ship, f"hydrostatic_{axis}_range_deg"))
        grids.append(np.radians(np.linspace(-span, span, points)) if points > 1
                     else np.zeros(1))
    return grids[0], grids[1], grids[2]


_SCENE_TABLES: dict[str, tuple[HydrostaticTable, str]] = {}
_DEFAULT_KEY: str | None = None
_FALLBACK_DIR: Path | None = None


def _default_key() -> str:
    global _DEFAULT_KEY
    if _DEFAULT_KEY is None:
        _DEFAULT_KEY = table_key(load_hull(default_hull_dir()), DEFAULT_Z_GRID,
                                 DEFAULT_PITCH_GRID, DEFAULT_ROLL_GRID)
    return _DEFAULT_KEY


def _writable_table_dir() -> Path:
    """The cache folder, or (unwritable) one temporary folder of this process, removed at exit."""
    global _FALLBACK_DIR
    cache = _cache_dir()
    try:
        cache.mkdir(parents=True, exist_ok=True)
        if os.access(cache, os.W_OK):
            return cache
    except OSError:
        pass
    if _FALLBACK_DIR is None:
        import atexit
        import shutil
        import tempfile
        _FALLBACK_DIR = Path(tempfile.mkdtemp(prefix="ridge-hydrostatics-"))
        atexit.register(shutil.rmtree, _FALLBACK_DIR, True)
    return _FALLBACK_DIR


def hull_table(hull: Hull, z, pitch, roll) -> tuple[HydrostaticTable, str]:
    """The table of ``hull`` on the grids and the file that holds it: ``""`` for the Table 9
    table (:func:`default_table`, what an empty ``table_file`` means), otherwise
    ``hydrostatics_<key>.npz`` in the cache folder (``$RIDGE_CACHE_DIR``, default
    ``~/.cache/ice-ridge-dem``), built once per :func:`table_key` and written atomically."""
    key = table_key(hull, z, pitch, roll)
    if key == _default_key():
        return default_table(), ""
    if key in _SCENE_TABLES and Path(_SCENE_TABLES[key][1]).is_file():
        return _SCENE_TABLES[key]
    path = _writable_table_dir() / f"hydrostatics_{key[:24]}.npz"
    table = None
    if path.is_file():
        try:
            table = HydrostaticTable.load(path)
            if table.key != key:
                table = None   # a damaged or colliding file: rebuilt below
        except ValueError:
            table = None
    if table is None:
        table = HydrostaticTable.build(hull, z, pitch, roll)
        table.save(path)
    _SCENE_TABLES[key] = (table, str(path))
    return table, str(path)


# --------------------------------------------------------------------------------------------
# equilibrium and stability

@dataclass(frozen=True)
class Equilibrium:
    """Free-floating equilibrium (roll 0): CG height ``z`` [m], ``pitch`` [rad] (bow down +),
    ``draft`` keel depth below the waterline at the CG station [m], ``trim`` bow-down trim over
    the hull's overall length, L_oa tan(pitch) [m], displaced ``volume`` [m³], metacentric heights
    ``gm_t``, ``gm_l`` [m] (at constant displacement)."""

    z: float
    pitch: float
    draft: float
    trim: float
    volume: float
    gm_t: float
    gm_l: float


_EQUILIBRIUM_RESIDUAL = 1e-12   # relative volume and moment residual accepted as floating


def equilibrium(table: HydrostaticTable, mass: float, rho_water: float = 1000.0,
                step: float = 1e-4) -> Equilibrium:
    """Solve V(z, pitch, 0) = mass / ρ and S_x = 0 (buoyancy through the CG) with scipy, then the
    metacentric heights from the spline derivatives (central differences, ``step`` in m and rad):
    GM_T = -(∂S_y/∂roll) / V,  GM_L = (dS_x/dpitch at constant V) / V."""
    from scipy.optimize import brentq, root

    if not (math.isfinite(mass) and mass > 0):
        raise ValueError(f"equilibrium: mass [kg] must be positive, got {mass}")
    if not (math.isfinite(rho_water) and rho_water > 0):
        raise ValueError(f"equilibrium: rho_water [kg/m³] must be positive, got {rho_water}")
    target = mass / rho_water
    f = table.volume_moments
    v_lo, v_hi = f(table.z[-1], 0, 0)[0], f(table.z[0], 0, 0)[0]
    if not v_lo < target < v_hi:
        raise ValueError(f"equilibrium: displacement {target:.4g} m³ outside the table's range "
                         f"[{v_lo:.4g}, {v_hi:.4g}] m³ (z grid {table.z[0]}..{table.z[-1]} m)")
    z0 = brentq(lambda z: f(z, 0.0, 0.0)[0] - target, table.z[0], table.z[-1], xtol=1e-12)
    scale = target * (table.z[-1] - table.z[0])

    def residual(x):
        v, sx, _ = f(x[0], x[1], 0.0)
        return [(v - target) / target, sx / scale]

    sol = root(residual, [z0, 0.0], method="hybr", options={"xtol": 1e-13})
    # "not making good progress" at xtol 1e-13 is hybr at the spline's round-off (scipy 1.17:
    # status 5 with residuals of 1e-16): a solution all the same
    if not (sol.success or np.max(np.abs(sol.fun)) <= _EQUILIBRIUM_RESIDUAL):
        raise ValueError(f"equilibrium: no floating position found ({sol.message})")
    z, pitch = (float(a) for a in sol.x)
    volume = f(z, pitch, 0.0)[0]
    h = step
    ds_y_droll = (f(z, pitch, h)[2] - f(z, pitch, -h)[2]) / (2 * h)
    dv_dz = (f(z + h, pitch, 0)[0] - f(z - h, pitch, 0)[0]) / (2 * h)
    dv_dp = (f(z, pitch + h, 0)[0] - f(z, pitch - h, 0)[0]) / (2 * h)
    ds_x_dz = (f(z + h, pitch, 0)[1] - f(z - h, pitch, 0)[1]) / (2 * h)
    ds_x_dp = (f(z, pitch + h, 0)[1] - f(z, pitch - h, 0)[1]) / (2 * h)
    gm_t = -ds_y_droll / volume
    gm_l = (ds_x_dp - ds_x_dz * dv_dp / dv_dz) / volume
    keel = table.hull.keel_z
    length = float(max(p.vertices[:, 0].max() for p in table.hull.parts)
                   - min(p.vertices[:, 0].min() for p in table.hull.parts))
    draft = -(z + keel * math.cos(pitch))
    return Equilibrium(z, pitch, draft, length * math.tan(pitch), volume, gm_t, gm_l)


# --------------------------------------------------------------------------------------------
# component

class Hydrostatics(Component):
    """Hydrostatic force element: buoyancy force and restoring moments from the table (§4.3).

    Input ``hull`` (rigid-body state of the ship CG); output ``force`` (buoyancy only — gravity is
    applied by the rigid body), world axes, moment about the CG.
    """

    description = "Hydrostatic buoyancy and restoring moments of the ship hull from a precomputed table"
    ports = (
        Port("hull", RIGID_BODY_STATE, "input", "ship CG pose (z, roll, pitch, yaw used)"),
        Port("force", WRENCH, "output", "buoyancy force and moment about the CG"),
    )
    resource_parameters = ("table_file",)
    feedthrough_inputs = ("hull.z", "hull.roll", "hull.pitch", "hull.yaw")
    parameters = (
        Parameter("table_file", "", "",
                  "hydrostatic table .npz; empty = the Table 9 hull (cached); in the FMU a "
                  "relative path is relative to its resources folder (default: the Table 9 "
                  "table precomputed there at build time)", type=str),
        Parameter("rho_water", 1000.0, "kg/m3", "water density", low=1.0, high=2000.0),
        Parameter("g", G_DEFAULT, "m/s2", "gravitational acceleration", low=0.0, high=100.0),
    )

    #: Resource file name of the precomputed Table 9 table inside the FMU.
    FMU_TABLE_FILE = "hydrostatics_table9.npz"

    def __init__(self, **params):
        super().__init__(**params)
        self.table: HydrostaticTable | None = None

    @classmethod
    def fmu_build_resources(cls, directory: Path, parameter_start: dict) -> dict:
        """FMU build hook (models.fmu_adapter.build_fmu): unless a table file is given, write
        the Table 9 table into the FMU's resources so the FMU never builds or caches one."""
        if parameter_start.get("table_file"):
            return {}
        default_table().save(Path(directory) / cls.FMU_TABLE_FILE)
        return {"table_file": cls.FMU_TABLE_FILE}

    def initialize(self, t0: float = 0.0) -> None:
        super().initialize(t0)
        file = self.p["table_file"]
        self.table = HydrostaticTable.load(file) if file else default_table()
        if not self._update():
            s = self.get_port("hull")
            raise ValueError(f"Hydrostatics: initial pose z={s['z']!r}, pitch={s['pitch']!r}, "
                             f"roll={s['roll']!r}, yaw={s['yaw']!r} gives no finite buoyancy")

    def _update(self) -> bool:
        """Outputs for the current pose; False (outputs unchanged) when the pose or the result
        is not finite."""
        s = self.get_port("hull")
        if not all(math.isfinite(s[k]) for k in ("z", "pitch", "roll", "yaw")):
            return False
        fz, mx, my = self.table.evaluate(s["z"], s["pitch"], s["roll"], s["yaw"],
                                         rho_water=self.p["rho_water"], g=self.p["g"])
        if not (math.isfinite(fz) and math.isfinite(mx) and math.isfinite(my)):
            return False
        self.set_port("force", {"fx": 0.0, "fy": 0.0, "fz": fz, "mx": mx, "my": my, "mz": 0.0})
        return True

    def evaluate(self) -> None:
        """Outputs for the current pose (direct feedthrough); unchanged when not finite."""
        if self.table is not None:
            self._update()

    def step(self, t: float, dt: float) -> bool:
        if not (math.isfinite(t) and math.isfinite(dt) and dt > 0.0):
            return False
        if self.table is None:
            self.initialize(t)
        if not self._update():
            return False
        self.time = t + dt
        return True
