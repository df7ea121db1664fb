"""Rubble-ice generation: convex polygonal prisms (source study §3.3-3.4, SPEC §2).

Shape ``"polygon"`` (the source study's algorithm):

* AABB width (x) ~ Beta(6.22, 72.09), length (y) ~ Beta(6.47, 73.89); the beta variate is
  the dimension in metres (Tables 2-3, eq. 20).
* Edge count = round(10 * Beta(14.16, 12.23)) clamped to [4, 8] (Table 4, §3.4.1).
* Polygon of §3.4.2 on the unit square [-1/2, 1/2]^2.  Its boundary is cut into eight
  half-edges, walked counter-clockwise from the corner (1/2, -1/2):
  right-lower, right-upper, top-right, top-left, left-upper, left-lower, bottom-left,
  bottom-right.  The base points P1..P4 lie on the 1st, 3rd, 5th and 7th half-edge (one per
  square edge, each in its own quadrant, the "rotated quadrilateral" of Fig. 25); the extra
  vertex E_c of a 5..8-edge piece (c = 1..k-4, Figs. 26-27) lies on the half-edge after P_c:
  E1 keeps P1's x and takes y = r * y(P2) = r / 2 with r uniform in [0, 1] ("between
  [0 1] of the y coordinate of the following vertex"), i.e. uniform on the right edge's
  upper half; E2 keeps P2's y and takes x = r * x(P3) = -r / 2; and so on round the square.
  Consequences: one point on every square edge, so after scaling the AABB is exactly the
  sampled width x length; all vertices on the square's boundary in counter-clockwise order,
  at most two per square edge, so the polygon is strictly convex; a quadrilateral's area is
  (1 + (y3 - y1)(x2 - x4)) / 2 >= 1/2 of its box, on average 5/8 (the source measured 65 %
  for real pieces, §3.4.2).
* Scale x by the width and y by the length, extrude to z = +-thickness/2, move the centroid
  to the origin (§3.4.2), triangulate (fan from the first vertex, §3.4.3; two triangles per
  side quad), and compute mass properties with :mod:`dem_core.engine.mass` (§3.5).

``vertex_margin`` (default 0.05, a choice of this code; the source leaves it open) keeps
every random vertex off both ends of its half-edge: its position along the half-edge is
uniform in [margin, 1 - margin] of the half-edge's length.  Two vertices are then at least
margin / sqrt(2) x (shorter box side) apart, so no sliver faces reach the contact code.  ``vertex_margin=0``
is the source's construction exactly.

Shape ``"box"`` (the legacy cuboid): user length L (y), width W (x) and thickness T (z),
each varied uniformly per piece: length by +-50 %, width by +-10 %, thickness by +-5 %
(the order L, W, T of SPEC §2 matched to 50 %, 10 %, 5 %).  T is the ``thickness`` argument.

Every random number comes from one ``numpy.random.default_rng(seed)``, drawn in a fixed
order for all pieces at once, so a seed reproduces a ridge exactly.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from dem_core.engine.mass import batched_mass_properties

__all__ = ["RubbleSet", "RubblePiece", "generate_rubble", "DEFAULT_PARAMS", "SHAPES"]

SHAPES = ("polygon", "box")

#: Every overridable parameter, with its default (SI units).
DEFAULT_PARAMS = {
    # polygon shape (source study Tables 2-4, §3.4.1)
    "width_beta": (6.22, 72.09),  # (a, b) of the AABB width in m (Table 3)
    "length_beta": (6.47, 73.89),  # (a, b) of the AABB length in m (Table 2, "height")
    "edges_beta": (14.16, 12.23),  # (a, b) of edge count / edges_scale (Table 4)
    "edges_scale": 10.0,  # edge count = round(edges_scale * variate)
    "edge_range": (4, 8),  # clamp of the edge count; the construction allows 4..8
    "vertex_margin": 0.05,  # fraction of each half-edge kept free of vertices at both ends
    # box shape (legacy)
    "box_length": 0.08,  # m, nominal y size
    "box_width": 0.08,  # m, nominal x size
    "box_length_variation": 0.5,  # +- fraction, uniform
    "box_width_variation": 0.1,
    "box_thickness_variation": 0.05,
}
_POLYGON_PARAMS = ("width_beta", "length_beta", "edges_beta", "edges_scale", "edge_range",
                   "vertex_margin")
_BOX_PARAMS = ("box_length", "box_width", "box_length_variation", "box_width_variation",
               "box_thickness_variation")
_MIN_EDGES, _MAX_EDGES = 4, 8


# --------------------------------------------------------------------------- containers

@dataclass(frozen=True)
class RubblePiece:
    """One rubble piece: a convex prism in its body frame (centroid at the origin), SI units."""

    index: int
    n_edges: int
    aabb: np.ndarray  #: (3,) m: x width, y length, z thickness
    vertices: np.ndarray  #: (2 n_edges, 3) m: bottom ring then top ring, CCW seen from +z
    faces: np.ndarray  #: (4 n_edges - 4, 3) outward triangles, indices into ``vertices``
    volume: float  #: m^3
    area: float  #: m^2
    inertia: np.ndarray  #: (3, 3) m^5 = kg m^2 at unit density, about the centroid


@dataclass(frozen=True, eq=False)
class RubbleSet:
    """Generated rubble, structure-of-arrays (SI units).

    Flat layout: piece i owns ``flat_vertices[vert_offset[i]:vert_offset[i+1]]`` and the
    triangles ``flat_faces[face_offset[i]:face_offset[i+1]]``, whose entries are GLOBAL row
    indices into ``flat_vertices`` (as ``triangles`` in dem_core.engine.geometry).  The per-piece
    views ``vertices[i]`` / ``faces[i]`` / ``pieces[i]`` use LOCAL indices.
    Indexing the set itself, ``rubble[i]``, gives ``pieces[i]``.
    """

    shape: str
    thickness: float  #: m, the requested (nominal) thickness
    seed: int
    params: dict
    n_edges: np.ndarray  #: (n,) int64
    aabb: np.ndarray  #: (n, 3) m: x width, y length, z thickness, as sampled
    vert_offset: np.ndarray  #: (n+1,) int64
    flat_vertices: np.ndarray  #: (NV, 3) m, body frames, each centroid at the origin
    face_offset: np.ndarray  #: (n+1,) int64
    flat_faces: np.ndarray  #: (NT, 3) int64 global indices, outward triangles
    volume: np.ndarray  #: (n,) m^3
    area: np.ndarray  #: (n,) m^2
    inertia: np.ndarray  #: (n, 3, 3) m^5 = kg m^2 at unit density, about each centroid

    def __len__(self) -> int:
        return len(self.n_edges)

    def __getitem__(self, i) -> RubblePiece:
        return self.pieces[i]

    def __iter__(self):
        return (self.pieces[i] for i in range(len(self)))

    @cached_property
    def vertices(self) -> list:
        """Per-piece (k, 3) vertex views (m), body frame."""
        if len(self) == 0:
            return []
        return np.split(self.flat_vertices, self.vert_offset[1:-1])

    @cached_property
    def faces(self) -> list:
        """Per-piece (m, 3) outward triangles with LOCAL vertex indices."""
        if len(self) == 0:
            return []
        local = self.flat_faces - np.repeat(self.vert_offset[:-1], np.diff(self.face_offset))[:, None]
        return np.split(local, self.face_offset[1:-1])

    @property
    def pieces(self) -> "_Pieces":
        return _Pieces(self)

    def mass(self, density: float) -> np.ndarray:
        """(n,) kg for a density in kg/m^3."""
        return self.volume * float(density)


class _Pieces:
    """Sequence view: ``pieces[i]`` builds a RubblePiece on demand."""

    def __init__(self, rubble: RubbleSet):
        self._rubble = rubble

    def __len__(self) -> int:
        return len(self._rubble)

    def __getitem__(self, i):
        r = self._rubble
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(r)))]
        i = int(i)
        if i < 0:
            i += len(r)
        if not 0 <= i < len(r):
            raise IndexError(f"piece index out of range [0, {len(r) - 1}]")
        v0, v1 = r.vert_offset[i], r.vert_offset[i + 1]
        f0, f1 = r.face_offset[i], r.face_offset[i + 1]
        return RubblePiece(
            index=i, n_edges=int(r.n_edges[i]), aabb=r.aabb[i], vertices=r.flat_vertices[v0:v1],
            faces=r.flat_faces[f0:f1] - v0, volume=float(r.volume[i]), area=float(r.area[i]),
            inertia=r.inertia[i])

    def __iter__(self):
        return (self[i] for i in range(len(self)))


# --------------------------------------------------------------------------- validation

def _finite_positive(name, value, unit=""):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name}: must be a finite real number > 0{unit}, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name}: must be finite and > 0{unit}, got {value!r}")
    return value


def _beta_pair(name, value):
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a pair (a, b) of beta shape parameters, "
                         f"each finite and > 0, got {value!r}") from None
    return (_finite_positive(f"{name}[0] (a)", a), _finite_positive(f"{name}[1] (b)", b))


def _fraction(name, value, upper, upper_text):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite number in [0, {upper_text}), got {value!r}")
    value = float(value)
    if not 0.0 <= value < upper:
        raise ValueError(f"{name}: must lie in [0, {upper_text}), got {value!r}")
    return value


def _resolve_params(shape, params):
    unknown = sorted(set(params) - set(DEFAULT_PARAMS))
    if unknown:
        raise ValueError(f"unknown rubble parameter(s) {', '.join(unknown)}; allowed: "
                         f"{', '.join(DEFAULT_PARAMS)}")
    foreign = _BOX_PARAMS if shape == "polygon" else _POLYGON_PARAMS
    wrong = sorted(set(params) & set(foreign))
    if wrong:
        raise ValueError(f"parameter(s) {', '.join(wrong)} do not apply to shape={shape!r}; "
                         f"allowed for it: {', '.join(_POLYGON_PARAMS if shape == 'polygon' else _BOX_PARAMS)}")
    p = {**DEFAULT_PARAMS, **params}
    out = {}
    if shape == "polygon":
        for name in ("width_beta", "length_beta", "edges_beta"):
            out[name] = _beta_pair(name, p[name])
        out["edges_scale"] = _finite_positive("edges_scale", p["edges_scale"])
        try:
            lo, hi = p["edge_range"]
        except (TypeError, ValueError):
            raise ValueError(f"edge_range: must be a pair (min, max) of integers with "
                             f"{_MIN_EDGES} <= min <= max <= {_MAX_EDGES}, got {p['edge_range']!r}") from None
        if not all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in (lo, hi)) \
                or not _MIN_EDGES <= lo <= hi <= _MAX_EDGES:
            raise ValueError(f"edge_range: must be integers with {_MIN_EDGES} <= min <= max <= "
                             f"{_MAX_EDGES}, got {p['edge_range']!r}")
        out["edge_range"] = (int(lo), int(hi))
        out["vertex_margin"] = _fraction("vertex_margin", p["vertex_margin"], 0.5, "0.5")
    else:
        out["box_length"] = _finite_positive("box_length", p["box_length"], " m")
        out["box_width"] = _finite_positive("box_width", p["box_width"], " m")
        for name in ("box_length_variation", "box_width_variation", "box_thickness_variation"):
            out[name] = _fraction(name, p[name], 1.0, "1 (fraction of the nominal size)")
    return out


# --------------------------------------------------------------------------- construction

# Half-edges of the unit square, counter-clockwise from (1/2, -1/2): start point, direction
# (length 1/2).  Even slots hold the base points P1..P4, odd slots the extra vertices E1..E4.
_HALF_EDGE_START = np.array([[0.5, -0.5], [0.5, 0.0], [0.5, 0.5], [0.0, 0.5],
                             [-0.5, 0.5], [-0.5, 0.0], [-0.5, -0.5], [0.0, -0.5]])
_HALF_EDGE_STEP = np.array([[0.0, 0.5], [0.0, 0.5], [-0.5, 0.0], [-0.5, 0.0],
                            [0.0, -0.5], [0.0, -0.5], [0.5, 0.0], [0.5, 0.0]])


@njit(cache=True)
def _polygon_unit_kernel(n_edges, base_uniform, extra_uniform, margin, poly_offset,
                         half_edge_start, half_edge_step, out):
    """CCW polygon vertices on the unit square's boundary (§3.4.2), flat rows per piece.

    Slot order P1, E1, P2, E2, P3, E3, P4, E4 along the eight half-edges; E_c exists when
    c <= k - 4.  P_c uses base_uniform[:, c-1], E_c extra_uniform[:, c-1].
    """
    span = 1.0 - 2.0 * margin
    for i in range(len(n_edges)):
        extra = n_edges[i] - 4
        row = poly_offset[i]
        for c in range(4):
            for slot, uniform, present in ((2 * c, base_uniform[i, c], True),
                                           (2 * c + 1, extra_uniform[i, c], c < extra)):
                if present:
                    t = margin + span * uniform  # position along the half-edge
                    out[row, 0] = half_edge_start[slot, 0] + t * half_edge_step[slot, 0]
                    out[row, 1] = half_edge_start[slot, 1] + t * half_edge_step[slot, 1]
                    row += 1


@njit(cache=True)
def _box_unit_kernel(poly_offset, out):
    for i in range(len(poly_offset) - 1):
        row = poly_offset[i]
        out[row, 0], out[row, 1] = 0.5, -0.5
        out[row + 1, 0], out[row + 1, 1] = 0.5, 0.5
        out[row + 2, 0], out[row + 2, 1] = -0.5, 0.5
        out[row + 3, 0], out[row + 3, 1] = -0.5, -0.5


@njit(cache=True)
def _extrude_kernel(n_edges, poly_offset, polygon_unit, width, length, thickness,
                    vert_offset, face_offset, vertices, faces):
    """Scale the unit polygon to width x length, extrude to +-thickness/2 and write the
    prism's outward triangles: top fan, bottom fan (reversed), two per side quad."""
    for i in range(len(n_edges)):
        k = n_edges[i]
        p0 = poly_offset[i]
        v0 = vert_offset[i]
        half = 0.5 * thickness[i]
        for j in range(k):
            x = polygon_unit[p0 + j, 0] * width[i]
            y = polygon_unit[p0 + j, 1] * length[i]
            vertices[v0 + j, 0] = x
            vertices[v0 + j, 1] = y
            vertices[v0 + j, 2] = -half
            vertices[v0 + k + j, 0] = x
            vertices[v0 + k + j, 1] = y
            vertices[v0 + k + j, 2] = half
        f = face_offset[i]
        for j in range(1, k - 1):
            faces[f, 0], faces[f, 1], faces[f, 2] = v0 + k, v0 + k + j, v0 + k + j + 1
            f += 1
        for j in range(1, k - 1):
            faces[f, 0], faces[f, 1], faces[f, 2] = v0, v0 + j + 1, v0 + j
            f += 1
        for j in range(k):
            jn = (j + 1) % k
            faces[f, 0], faces[f, 1], faces[f, 2] = v0 + j, v0 + jn, v0 + k + jn
            faces[f + 1, 0], faces[f + 1, 1], faces[f + 1, 2] = v0 + j, v0 + k + jn, v0 + k + j
            f += 2


@njit(cache=True)
def _shift_kernel(vert_offset, centroid, vertices):
    for i in range(len(vert_offset) - 1):
        for v in range(vert_offset[i], vert_offset[i + 1]):
            for a in range(3):
                vertices[v, a] -= centroid[i, a]


def _assemble(n_edges, polygon_kind, width, length, thickness, base_uniform=None,
              extra_uniform=None, margin=0.0):
    """Polygon, extrusion, triangulation, mass properties and centring (§3.4.2-3.5)."""
    n = len(n_edges)
    k = np.ascontiguousarray(n_edges, dtype=np.int64)
    poly_offset = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(k, out=poly_offset[1:])
    vert_offset = 2 * poly_offset
    face_offset = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(4 * k - 4, out=face_offset[1:])

    polygon = np.empty((poly_offset[-1], 2))
    if polygon_kind == "polygon":
        _polygon_unit_kernel(k, base_uniform, extra_uniform, margin, poly_offset,
                             _HALF_EDGE_START, _HALF_EDGE_STEP, polygon)
    else:
        _box_unit_kernel(poly_offset, polygon)
    flat_vertices = np.empty((vert_offset[-1], 3))
    flat_faces = np.empty((face_offset[-1], 3), dtype=np.int64)
    _extrude_kernel(k, poly_offset, polygon, width, length, thickness,
                    vert_offset, face_offset, flat_vertices, flat_faces)
    volume, centroid, inertia, area = batched_mass_properties(
        flat_vertices, vert_offset, flat_faces, face_offset)
    # §3.4.2: the body frame has its origin at the centroid
    _shift_kernel(vert_offset, centroid, flat_vertices)
    return vert_offset, flat_vertices, face_offset, flat_faces, volume, area, inertia


def generate_rubble(n, thickness, *, shape="polygon", seed=0, **params) -> RubbleSet:
    """Generate ``n`` convex rubble-ice prisms (source study §3.3-3.5).

    Parameters
    ----------
    n : int >= 0
        Number of pieces.
    thickness : float > 0, m
        Rubble thickness (z extent); for ``shape="box"`` the nominal thickness T.
    shape : "polygon" | "box"
    seed : int >= 0
        Seed of the single ``numpy.random.default_rng`` that draws everything.
    **params
        Overrides of :data:`DEFAULT_PARAMS`: ``width_beta``, ``length_beta``, ``edges_beta``
        (pairs a, b > 0), ``edges_scale`` (> 0), ``edge_range`` (4 <= min <= max <= 8),
        ``vertex_margin`` in [0, 0.5) for the polygon shape; ``box_length``, ``box_width``
        (m, > 0) and ``box_length_variation``, ``box_width_variation``,
        ``box_thickness_variation`` in [0, 1) for the box shape.

    Returns
    -------
    RubbleSet (unit-density volume, area and inertia about each centroid).
    """
    if isinstance(n, bool) or not isinstance(n, numbers.Integral):
        raise ValueError(f"n: must be an integer >= 0 (number of pieces), got {n!r}")
    if n < 0:
        raise ValueError(f"n: must be >= 0 (number of pieces), got {n}")
    n = int(n)
    thickness = _finite_positive("thickness", thickness, " m")
    if shape not in SHAPES:
        raise ValueError(f"shape: must be one of {', '.join(map(repr, SHAPES))}, got {shape!r}")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    seed = int(seed)
    p = _resolve_params(shape, params)
    rng = np.random.default_rng(seed)

    if shape == "polygon":
        # fixed draw order, all pieces at once: same seed -> same ridge
        width = rng.beta(*p["width_beta"], size=n)
        length = rng.beta(*p["length_beta"], size=n)
        edge_variate = rng.beta(*p["edges_beta"], size=n)
        base_uniform = rng.random((n, 4))
        extra_uniform = rng.random((n, 4))
        lo, hi = p["edge_range"]
        n_edges = np.clip(np.rint(p["edges_scale"] * edge_variate), lo, hi).astype(np.int64)
        thick = np.full(n, thickness)
        assembled = _assemble(n_edges, "polygon", width, length, thick, base_uniform,
                              extra_uniform, p["vertex_margin"])
    else:
        variation = rng.uniform(-1.0, 1.0, size=(n, 3))
        width = p["box_width"] * (1.0 + p["box_width_variation"] * variation[:, 0])
        length = p["box_length"] * (1.0 + p["box_length_variation"] * variation[:, 1])
        thick = thickness * (1.0 + p["box_thickness_variation"] * variation[:, 2])
        n_edges = np.full(n, 4, dtype=np.int64)
        assembled = _assemble(n_edges, "box", width, length, thick)

    vert_offset, flat_vertices, face_offset, flat_faces, volume, area, inertia = assembled
    return RubbleSet(
        shape=shape, thickness=thickness, seed=seed, params=p, n_edges=n_edges,
        aabb=np.column_stack([width, length, thick]) if n else np.zeros((0, 3)),
        vert_offset=vert_offset, flat_vertices=flat_vertices, face_offset=face_offset,
        flat_faces=flat_faces, volume=volume, area=area, inertia=inertia)
