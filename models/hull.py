"""Parametric icebreaking hull for the Table 9 ship, and a loader for hulls made of convex OBJ parts.

The source study (§4.3.1, Fig. 49) splits the ship into 5 convex subparts, each an OBJ file, placed
in the ship by the position of its centre of gravity read from a text file.  No hull file is given,
so :func:`build_hull_parts` builds one from main dimensions (SPEC §2, "Ship"):

* Construction frame: x forward from the aft end of the design waterline (the transom), y to port,
  z up from the design waterline; keel at ``z = -design_draft``, deck at ``depth - design_draft``.
* Midbody section: flat bottom, 45° bilge chamfers, sides flared outward by ``side_flare_deg``
  (waterline half-breadth B/2 at z = 0).
* Bow: two plane sides through a straight stem inclined at ``stem_angle_deg`` (φ, to the
  horizontal), cutting the design waterline at ``waterline entrance angle`` α (half angle).  A side
  plane through the stem line with waterline angle α has, in every section, the slope
  dz/dy = tan φ / tan α, so both φ and α are exact (the Lindqvist angles, eq. 19).
* Stern: bottom rising linearly over ``run_length`` to ``transom_immersion`` below the waterline,
  waterline narrowing to ``transom_half_beam`` at a vertical transom.

The hull is the intersection of these half-spaces, cut by planes x = const into 5 convex parts
(stern, aft body, midbody, forebody, bow).  Every part is convex by construction (an intersection
of half-spaces); neighbouring parts share their cut face exactly, so volumes add without overlap.
(This faceted hull happens to be convex as a whole too; the split keeps the parts compact for the
DEM contact search and follows the source's file layout.  User hulls need only convex parts.)

Ship body frame (used by ``hull_parts.txt`` and :mod:`models.hydrostatics`): origin at the ship
CG, x forward, y to port, z up.  The CG lies on the centreline at ``kg`` above the keel and, unless
``lcg`` is given, longitudinally at the centre of buoyancy of the design waterline, so the hull floats
level at the design draft when its displacement equals the ship mass.

File layout (any user hull): a parts file (default name ``hull_parts.txt``) with lines
``name file cg_x cg_y cg_z`` (``#`` starts a comment; ``file`` relative to the parts file); each
OBJ holds one closed, outward-oriented convex polyhedron in the part's own frame, which is placed
in the ship body frame by adding ``(cg_x, cg_y, cg_z)`` [m].  The shipped OBJ files have their
volume centroid at the origin, so that offset is the part's centre of gravity (uniform density).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from dem_core.io.atomic import atomic_path

#: Name of the parts list inside a hull directory.
PARTS_FILE = "hull_parts.txt"
#: Names of the 5 subparts of the parametric hull, aft to fore.
PART_NAMES = ("stern", "aft_body", "midbody", "forebody", "bow")

# Table 9 (source study §4.3.1): waterline length, beam, "draft" (= hull depth, SPEC §2), KG, and
# the initial CG z = -0.120 m, which puts the keel at -0.581 m (the design draft below).
TABLE9_LENGTH_WL = 5.754
TABLE9_BEAM = 1.045
TABLE9_DEPTH = 0.909
TABLE9_KG = 0.461
TABLE9_INITIAL_CG_Z = -0.120
TABLE9_MASS = 1433.13


def default_hull_dir() -> Path:
    """Directory of the shipped Table 9 hull (``models/data/hull_table9``)."""
    return Path(__file__).resolve().parent / "data" / "hull_table9"


@dataclass(frozen=True)
class HullParameters:
    """Main dimensions [m] and angles [deg] of the parametric icebreaking hull.

    Defaults: Table 9 dimensions; the chamfer size was chosen so that the design waterline
    (draft 0.581 m, keel at CG z - KG with CG z = -0.120 m) displaces the Table 9 mass of
    1433.13 kg in fresh water (1.4331 m³); see :func:`models.hydrostatics.equilibrium`.
    """

    length_wl: float = TABLE9_LENGTH_WL  # design waterline length, transom to stem [m]
    beam: float = TABLE9_BEAM  # waterline beam [m]
    depth: float = TABLE9_DEPTH  # keel to deck [m]
    design_draft: float = TABLE9_KG - TABLE9_INITIAL_CG_Z  # keel to design waterline [m]
    kg: float = TABLE9_KG  # CG height above the keel [m]
    stem_angle_deg: float = 30.0  # φ: stem to horizontal [deg]
    entrance_angle_deg: float = 30.0  # α: waterline half angle at the stem [deg]
    side_flare_deg: float = 12.0  # midbody side inclination from vertical, outward up [deg]
    bilge_chamfer: float = 0.2518  # horizontal leg of the 45° bilge chamfer [m]
    run_length: float = 3.4  # length of the rising stern run, from the transom [m]
    transom_immersion: float = 0.0  # transom bottom below the design waterline [m]
    transom_half_beam: float = 0.22  # waterline half-breadth at the transom [m]
    lcg: float = math.nan  # CG x from the transom [m]; NaN = centre of buoyancy at design draft

    def __post_init__(self):
        positive = ("length_wl", "beam", "depth", "design_draft", "kg", "run_length")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"hull parameter {name!r} [m] must be a positive number, got {value!r}")
        for name, low, high in (("stem_angle_deg", 5.0, 85.0), ("entrance_angle_deg", 5.0, 85.0),
                                ("side_flare_deg", 0.0, 40.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise ValueError(f"hull parameter {name!r} [deg] = {value!r} outside [{low}, {high}]")
        if not self.design_draft < self.depth:
            raise ValueError(f"hull parameter 'design_draft' [m] = {self.design_draft} must be below "
                             f"'depth' = {self.depth}")
        if not 0.0 <= self.transom_immersion < self.design_draft:
            raise ValueError(f"hull parameter 'transom_immersion' [m] must be in [0, design_draft), "
                             f"got {self.transom_immersion}")
        if not 0.0 < self.transom_half_beam <= self.beam / 2:
            raise ValueError(f"hull parameter 'transom_half_beam' [m] must be in (0, beam/2], "
                             f"got {self.transom_half_beam}")
        bottom_half = self._bottom_half_breadth()
        if not 0.0 <= self.bilge_chamfer < bottom_half:
            raise ValueError(f"hull parameter 'bilge_chamfer' [m] must be in [0, {bottom_half:.4f}) "
                             f"(the unchamfered bottom half-breadth), got {self.bilge_chamfer}")
        if not (math.isnan(self.lcg) or (math.isfinite(self.lcg) and 0 < self.lcg < self.length_wl)):
            raise ValueError(f"hull parameter 'lcg' [m] must be NaN (automatic) or in (0, length_wl), "
                             f"got {self.lcg}")

    def _bottom_half_breadth(self) -> float:
        return self.beam / 2 - self.design_draft * math.tan(math.radians(self.side_flare_deg))


@dataclass
class HullPart:
    """One convex subpart: vertices [m] in the ship body frame, outward triangles."""

    name: str
    vertices: np.ndarray  # (n, 3) ship body frame
    triangles: np.ndarray  # (m, 3) int64, outward (counter-clockwise seen from outside)
    file: str = ""

    @property
    def volume(self) -> float:
        return float(_volume_centroid(self.vertices, self.triangles)[0])

    @property
    def centroid(self) -> np.ndarray:
        return _volume_centroid(self.vertices, self.triangles)[1]


@dataclass
class Hull:
    """A ship hull as convex parts in the ship body frame (origin at the CG); a hull from one
    mesh (:mod:`models.hull_mesh`) also keeps that mesh, ``mesh`` (one closed, possibly
    non-convex part), from which its hydrostatics are computed."""

    parts: list[HullPart]
    source: str = ""
    parameters: HullParameters | None = field(default=None, repr=False)
    mesh: HullPart | None = field(default=None, repr=False)

    @property
    def hydrostatic_hull(self) -> "Hull":
        """The geometry the hydrostatics clip: the mesh of a mesh hull (as a one-part hull),
        otherwise this hull's convex parts."""
        if self.mesh is None:
            return self
        return Hull([self.mesh], source=self.source)

    @property
    def volume(self) -> float:
        return sum(p.volume for p in self.parts)

    @property
    def keel_z(self) -> float:
        """Lowest point of the hull, body frame z [m] (= -KG for the Table 9 hull)."""
        return float(min(p.vertices[:, 2].min() for p in self.parts))

    def concatenated(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(vertices, triangles with global indices, part index of each triangle)."""
        verts, tris, owner, base = [], [], [], 0
        for i, part in enumerate(self.parts):
            verts.append(part.vertices)
            tris.append(part.triangles + base)
            owner.append(np.full(len(part.triangles), i, dtype=np.int64))
            base += len(part.vertices)
        return np.vstack(verts), np.vstack(tris).astype(np.int64), np.concatenate(owner)


# --------------------------------------------------------------------------------------------
# geometry helpers

def _volume_centroid(vertices: np.ndarray, triangles: np.ndarray) -> tuple[float, np.ndarray]:
    """Volume [m³] and centroid of a closed outward triangle mesh (tetrahedra from its first vertex)."""
    ref = vertices[0]
    a = vertices[triangles[:, 0]] - ref
    b = vertices[triangles[:, 1]] - ref
    c = vertices[triangles[:, 2]] - ref
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))
    volume = vol6.sum() / 6.0
    if volume == 0.0:
        return 0.0, ref.copy()
    centroid = ref + (vol6[:, None] * (a + b + c)).sum(axis=0) / (24.0 * volume)
    return float(volume), centroid


def _convex_polyhedron_from_halfspaces(normals: np.ndarray, offsets: np.ndarray):
    """Canonical outward triangle mesh of {p : normals @ p <= offsets} (bounded, non-empty).

    Vertices are the half-space intersection (qhull), rounded to 1e-10 m and sorted; each face is the
    polygon of the vertices lying on one plane, ordered counter-clockwise about its outward normal and
    fan-triangulated, so the output depends only on the vertex set (not on qhull's triangulation).
    """
    from scipy.optimize import linprog
    from scipy.spatial import HalfspaceIntersection

    norm = np.linalg.norm(normals, axis=1)
    A = normals / norm[:, None]
    b = offsets / norm
    # Chebyshev centre: a strictly interior point for qhull.
    res = linprog(np.r_[0.0, 0.0, 0.0, -1.0], A_ub=np.c_[A, np.ones(len(A))], b_ub=b,
                  bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    if not res.success or res.x[3] <= 1e-9:
        raise ValueError("hull half-spaces leave no interior (check the hull parameters)")
    hs = HalfspaceIntersection(np.c_[A, -b], res.x[:3])
    points = np.unique(np.round(hs.intersections, 10) + 0.0, axis=0)  # +0.0 removes -0.0
    scale = np.ptp(points, axis=0).max()
    tri_list = []
    seen_planes = []
    for n, d in zip(A, b):
        on = np.nonzero(np.abs(points @ n - d) <= 1e-8 * scale)[0]
        if len(on) < 3:
            continue
        key = tuple(np.round(np.r_[n, d], 9))
        if key in seen_planes:
            continue
        seen_planes.append(key)
        poly = points[on]
        centre = poly.mean(axis=0)
        u = poly[0] - centre
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        angle = np.arctan2((poly - centre) @ w, (poly - centre) @ u)
        loop = on[np.argsort(angle)]  # counter-clockwise about n (outward)
        start = np.argmin(loop)
        loop = np.roll(loop, -start)
        for i in range(1, len(loop) - 1):
            tri_list.append((loop[0], loop[i], loop[i + 1]))
    triangles = np.array(sorted(tri_list), dtype=np.int64)
    return points, triangles


def hull_halfspaces(params: HullParameters) -> tuple[np.ndarray, np.ndarray]:
    """Half-spaces ``A @ p <= b`` of the parametric hull, construction frame (see module doc)."""
    T, D, B = params.design_draft, params.depth, params.beam
    tan_phi = math.tan(math.radians(params.stem_angle_deg))
    tan_alpha = math.tan(math.radians(params.entrance_angle_deg))
    tan_flare = math.tan(math.radians(params.side_flare_deg))
    x_fp = params.length_wl
    slope_ratio = tan_alpha / tan_phi  # dy/dz of the bow sides in a section
    bottom_half = params._bottom_half_breadth()
    rise = (T - params.transom_immersion) / params.run_length  # tan of the stern bottom rise
    taper = (B / 2 - params.transom_half_beam) / params.run_length  # tan of the waterline taper aft
    rows = [
        ([0, 0, 1], D - T),  # deck
        ([0, 0, -1], T),  # flat bottom
        ([0, 1, -tan_flare], B / 2),  # flared sides: y <= B/2 + z tan(flare)
        ([0, -1, -tan_flare], B / 2),
        # 45° bilge chamfer meeting the bottom at y = bottom_half - chamfer
        ([0, 1, -1], bottom_half - params.bilge_chamfer + T),
        ([0, -1, -1], bottom_half - params.bilge_chamfer + T),
        # bow sides through the stem line z = (x - x_fp) tan φ, y = 0:  y <= (z - z_stem) tanα/tanφ
        ([tan_alpha, 1, -slope_ratio], tan_alpha * x_fp),
        ([tan_alpha, -1, -slope_ratio], tan_alpha * x_fp),
        # stern run: z >= -T + rise (run - x); waterline y <= B/2 - taper (run - x) (+ flare)
        ([-rise, 0, -1], T - rise * params.run_length),
        ([-taper, 1, -tan_flare], B / 2 - taper * params.run_length),
        ([-taper, -1, -tan_flare], B / 2 - taper * params.run_length),
        ([-1, 0, 0], 0.0),  # transom
    ]
    A = np.array([r[0] for r in rows], dtype=float)
    b = np.array([r[1] for r in rows], dtype=float)
    return A, b


def _midbody_section_vertices(params: HullParameters) -> np.ndarray:
    """(y, z) corners of the port half of the midbody section (bottom, chine, deck), construction frame."""
    T, D = params.design_draft, params.depth
    tan_flare = math.tan(math.radians(params.side_flare_deg))
    bottom_half = params._bottom_half_breadth()
    y_bottom = bottom_half - params.bilge_chamfer
    # chamfer y - z = y_bottom + T meets the side y = B/2 + z tan(flare)
    z_chine = (y_bottom + T - params.beam / 2) / (tan_flare - 1.0)
    return np.array([
        [y_bottom, -T],
        [params.beam / 2 + z_chine * tan_flare, z_chine],
        [params.beam / 2 + (D - T) * tan_flare, D - T],
    ])


def part_stations(params: HullParameters) -> np.ndarray:
    """x of the 6 part boundaries [m], construction frame: transom, stern|aft body, aft body|midbody,
    midbody|forebody (where the bow sides start to cut the midbody section), forebody|bow (half way
    from there to the stem's waterline point), stem head."""
    T, D = params.design_draft, params.depth
    tan_phi = math.tan(math.radians(params.stem_angle_deg))
    tan_alpha = math.tan(math.radians(params.entrance_angle_deg))
    slope_ratio = tan_alpha / tan_phi
    x_fp = params.length_wl
    section = _midbody_section_vertices(params)
    # bow side plane clears a section corner (y, z) while z_stem(x) <= z - y / slope_ratio
    z_stem_full = float(np.min(section[:, 1] - section[:, 0] / slope_ratio))
    x_full = x_fp + z_stem_full / tan_phi
    x_head = x_fp + (D - T) / tan_phi
    stations = np.array([0.0, params.run_length / 2, params.run_length, x_full,
                         (x_full + x_fp) / 2, x_head])
    if not np.all(np.diff(stations) > 1e-3):
        raise ValueError(
            "hull parameters leave no parallel midbody: run_length [m] must end before the bow "
            f"starts at x = {x_full:.3f} m (stations {np.round(stations, 3).tolist()})")
    return stations


def _design_lcb(params: HullParameters) -> float:
    """x of the centre of buoyancy at the design waterline [m], construction frame."""
    import trimesh

    A, b = hull_halfspaces(params)
    A = np.vstack([A, [0.0, 0.0, 1.0]])
    b = np.r_[b, 0.0]
    points, _ = _convex_polyhedron_from_halfspaces(A, b)
    return float(trimesh.convex.convex_hull(points).center_mass[0])


def build_hull_parts(params: HullParameters | None = None) -> Hull:
    """The 5 convex parts of the parametric hull, in the ship body frame (origin at the CG)."""
    params = params or HullParameters()
    A, b = hull_halfspaces(params)
    stations = part_stations(params)
    lcg = _design_lcb(params) if math.isnan(params.lcg) else params.lcg
    cg = np.array([lcg, 0.0, -params.design_draft + params.kg])  # construction frame
    parts = []
    for name, x0, x1 in zip(PART_NAMES, stations[:-1], stations[1:]):
        A_part = np.vstack([A, [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
        b_part = np.r_[b, -x0, x1]
        vertices, triangles = _convex_polyhedron_from_halfspaces(A_part, b_part)
        parts.append(HullPart(name, vertices - cg, triangles, file=f"{name}.obj"))
    return Hull(parts, source="parametric", parameters=params)


# --------------------------------------------------------------------------------------------
# files

def _format_obj(name: str, vertices: np.ndarray, triangles: np.ndarray) -> str:
    lines = [f"# hull part {name}: closed convex polyhedron, outward faces, metres, part frame "
             "(volume centroid at the origin)", f"o {name}"]
    lines += [f"v {x:.10f} {y:.10f} {z:.10f}" for x, y, z in (vertices + 0.0)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in triangles]
    return "\n".join(lines) + "\n"


def write_hull(hull: Hull, out_dir: str | Path) -> Path:
    """Write each part as ``<name>.obj`` (part frame: centroid at the origin) and ``hull_parts.txt``
    with the part centroids in the ship body frame. Returns the parts-file path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for part in hull.parts:
        centroid = np.round(part.centroid, 10) + 0.0
        file = part.file or f"{part.name}.obj"
        with atomic_path(out_dir / file) as tmp:
            tmp.write_text(_format_obj(part.name, part.vertices - centroid, part.triangles))
        rows.append(f"{part.name} {file} {centroid[0]:.10f} {centroid[1]:.10f} {centroid[2]:.10f}")
    header = ["# ship hull parts: name file cg_x cg_y cg_z [m]",
              "# cg = offset of the part frame (its volume centroid) in the ship body frame:",
              "# origin at the ship CG, x forward, y to port, z up"]
    if hull.parameters is not None:
        header.append("# generated by models.hull.write_default_hull from HullParameters:")
        for f in fields(hull.parameters):
            header.append(f"#   {f.name} = {getattr(hull.parameters, f.name)!r}")
    target = out_dir / PARTS_FILE
    with atomic_path(target) as tmp:
        tmp.write_text("\n".join(header + rows) + "\n")
    return target


def write_default_hull(out_dir: str | Path, params: HullParameters | None = None) -> Path:
    """Build the parametric Table 9 hull (or ``params``) and write it to ``out_dir``."""
    return write_hull(build_hull_parts(params), out_dir)


def check_convex_closed(vertices: np.ndarray, triangles: np.ndarray, label: str) -> None:
    """Raise ValueError naming ``label`` unless the mesh is closed (watertight, consistently wound),
    outward-oriented (positive volume) and convex (every vertex on or behind every face plane)."""
    import trimesh

    if len(triangles) < 4 or len(vertices) < 4:
        raise ValueError(f"hull part {label}: needs a closed polyhedron (>= 4 faces), "
                         f"got {len(triangles)} faces")
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    if not mesh.is_watertight:
        raise ValueError(f"hull part {label}: mesh is open (not watertight: some edges do not "
                         "join exactly two faces); each part must be a closed polyhedron")
    if not mesh.is_winding_consistent:
        raise ValueError(f"hull part {label}: face winding is inconsistent")
    if not mesh.volume > 0:
        raise ValueError(f"hull part {label}: faces point inward (volume {mesh.volume:.4g} m³ <= 0); "
                         "faces must be counter-clockwise seen from outside")
    verts = mesh.vertices
    normals = mesh.face_normals
    d = np.einsum("ij,ij->i", normals, verts[mesh.faces[:, 0]])
    size = float(np.ptp(verts, axis=0).max())
    excess = float((verts @ normals.T - d[None, :]).max())
    if excess > 1e-6 * size:
        raise ValueError(f"hull part {label}: mesh is not convex (a vertex lies {excess:.3g} m outside "
                         "a face plane); split it into convex subparts")


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of an OBJ (polygons fan-triangulated), via trimesh."""
    import trimesh

    try:
        loaded = trimesh.load(str(path), file_type="obj", process=True, force="mesh")
    except Exception as exc:  # trimesh raises assorted types on malformed files
        raise ValueError(f"hull part {path}: cannot read OBJ ({exc})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"hull part {path}: OBJ holds no triangle mesh")
    return np.asarray(loaded.vertices, dtype=float), np.asarray(loaded.faces, dtype=np.int64)


def load_hull(directory_or_parts_file: str | Path) -> Hull:
    """Load a hull made of convex OBJ parts (layout in the module doc).

    ``directory_or_parts_file``: a directory holding ``hull_parts.txt`` or the parts file itself.
    Every part must be closed, outward-oriented and convex; otherwise ValueError names the file.
    """
    path = Path(directory_or_parts_file)
    parts_file = path / PARTS_FILE if path.is_dir() else path
    if not parts_file.is_file():
        raise ValueError(f"hull: parts file {parts_file} not found (expected a directory with "
                         f"{PARTS_FILE} or the parts file itself)")
    parts = []
    seen = []
    for lineno, raw in enumerate(parts_file.read_text().splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if len(tokens) != 5:
            raise ValueError(f"hull parts file {parts_file} line {lineno}: expected "
                             f"'name file cg_x cg_y cg_z', got {raw!r}")
        name, file = tokens[0], tokens[1]
        try:
            offset = np.array([float(t) for t in tokens[2:]])
        except ValueError:
            raise ValueError(f"hull parts file {parts_file} line {lineno}: cg must be three numbers "
                             f"[m], got {tokens[2:]}") from None
        if not np.all(np.isfinite(offset)):
            raise ValueError(f"hull parts file {parts_file} line {lineno}: cg must be finite [m]")
        obj = (parts_file.parent / file)
        if not obj.is_file():
            raise ValueError(f"hull part {name}: OBJ file {obj} not found")
        vertices, triangles = _read_obj(obj)
        check_convex_closed(vertices, triangles, str(obj))
        for earlier_line, earlier in seen:
            same_name = earlier.name == name
            same_body = (earlier.vertices.shape == vertices.shape
                         and np.array_equal(earlier.vertices, vertices + offset))
            if same_name or same_body:
                # the same part twice doubles its contact force (and its volume): refused
                raise ValueError(
                    f"hull parts file {parts_file} line {lineno}: part {name!r} "
                    + ("has the name of" if same_name else "is the same solid (same vertices "
                       "at the same place) as")
                    + f" part {earlier.name!r} on line {earlier_line}; a hull lists each "
                    f"part once")
        parts.append(HullPart(name, vertices + offset, triangles, file=file))
        seen.append((lineno, parts[-1]))
    if not parts:
        raise ValueError(f"hull parts file {parts_file} lists no parts")
    return Hull(parts, source=str(parts_file))
