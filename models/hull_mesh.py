"""A ship hull from one closed mesh (issue 31 part 1): ``[ship] hull = "path/to/hull.stl"``.

A hull designer brings one closed, non-convex mesh from CAD (STL, OBJ, PLY, OFF, GLB: anything
trimesh reads). The DEM contact needs convex parts, the hydrostatics need the true surface:

1. **Read** (:func:`read_mesh`): trimesh, vertices merged (an STL is a triangle soup).
2. **Check** (:func:`check_mesh`): finite, one body, closed (every edge joins exactly two
   faces), consistently wound, outward (positive volume), no self-intersection (no edge of the
   mesh crosses a face it does not touch: :func:`self_intersections`). Each refusal is one
   :class:`MeshError` naming the file, what is wrong, where, and how to mend it.
3. **Decompose** (:func:`decompose`): approximate convex decomposition by CoACD
   (``coacd`` from the package index; concavity threshold ``ship.hull_concavity``, at most
   ``ship.subpart_count`` parts), in the mesh's own coordinates; every part is made the convex
   hull of its vertices (closed, outward, convex as :func:`models.hull.check_convex_closed`
   asks). The parts are cached by the mesh file's sha256 and the decomposition settings in
   ``$RIDGE_CACHE_DIR/hull_parts`` (default ``~/.cache/ice-ridge-dem/hull_parts``), written
   atomically (:mod:`dem_core.io.atomic`), so a scene decomposes its mesh once.
4. **Place** (:func:`mesh_hull`): mesh coordinates in ``ship.hull_units`` (m, cm, mm, in, ft),
   ``ship.hull_forward_axis`` to the bow (the ship's +x) and ``ship.hull_up_axis`` up (+z);
   +y = z x x (port). The origin of the ship body frame is the CG: ``ship.hull_cg`` (mesh
   coordinates), or, not set, the centre of buoyancy below ``ship.hull_waterline`` in x and y
   and ``ship.kg`` above the keel in z.
5. **Report** (:func:`hull_report`): part count, volume and surface of the union of the parts
   (manifold3d's boolean union) against the mesh's, the largest distance of the union's surface
   from the mesh's (and back): how far the contact surface departs from the designer's hull.

The :class:`models.hull.Hull` returned carries the convex parts (contact) and the mesh itself
(``Hull.mesh``): the hydrostatic table clips the mesh, not the parts
(:attr:`models.hull.Hull.hydrostatic_hull`). ``ridge hull MESH -o DIR`` writes the parts (VTK,
PNG, an OBJ parts folder) and the report.
"""
from __future__ import annotations

import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np

from dem_core.io.atomic import atomic_path
from models.ship_scene import MESH_UNITS  # metres per mesh unit (ship.hull_units)
from models.hull import Hull, HullPart, check_convex_closed

__all__ = ["DEFAULT_CONCAVITY", "MeshError", "MESH_UNITS", "check_mesh", "decompose",
           "hull_report", "hull_to_mesh", "mesh_hull", "parametric_hull_mesh", "read_mesh", "scene_mesh_hull",
           "self_intersections", "write_hull_outputs"]

#: CoACD's concavity threshold when ``ship.hull_concavity`` is not set (CoACD's own default)
DEFAULT_CONCAVITY = 0.05
#: largest mesh accepted (faces): the checks, the decomposition and every hydrostatic node
#: handle each face
MAX_FACES = 200_000
CACHE_FORMAT = "ridge-hull-parts"
CACHE_VERSION = 1
#: a part smaller than this fraction of the mesh volume is a sliver of the decomposition: dropped
SLIVER_FRACTION = 1e-6


class MeshError(ValueError):
    """A mesh hull that cannot be used: the message names the file, the problem and the mend."""


# --------------------------------------------------------------------------------------------
# reading and checking

def file_sha256(path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_mesh(path):
    """The mesh of ``path`` as a ``trimesh.Trimesh`` (coincident vertices merged; a file with
    several geometries is concatenated, then refused by :func:`check_mesh` as several bodies)."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        from dem_core.engine.errors import not_a_file
        raise MeshError(f"hull mesh {str(path)!r}: {not_a_file(path)}")
    try:
        mesh = trimesh.load(str(path), force="mesh", process=True)
    except Exception as exc:  # trimesh raises assorted types on unknown or malformed files
        raise MeshError(f"hull mesh {str(path)!r}: cannot read it as a mesh ({exc}); give a "
                        f"closed triangle mesh in a format trimesh reads (STL, OBJ, PLY, OFF, "
                        f"GLB)") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshError(f"hull mesh {str(path)!r}: holds no triangles")
    return mesh


def _edge_use(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges and how many faces use each."""
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return unique, counts


def check_mesh(mesh, label: str) -> None:
    """Raise :class:`MeshError` naming ``label`` unless the mesh is a usable hull: finite, at
    most :data:`MAX_FACES` faces, closed (every edge shared by exactly two faces), consistently
    wound, outward (positive volume), one body, no self-intersection."""
    verts = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    where = f"hull mesh {label}"
    if not np.all(np.isfinite(verts)):
        raise MeshError(f"{where}: {int((~np.isfinite(verts)).any(axis=1).sum())} vertices are "
                        f"not finite (NaN or inf); re-export the mesh")
    if len(faces) > MAX_FACES:
        raise MeshError(f"{where}: {len(faces):,} faces, limit {MAX_FACES:,}; decimate it (e.g. "
                        f"trimesh's simplify_quadric_decimation, or a coarser CAD export "
                        f"tolerance): a hull needs a few thousand faces")
    edges, counts = _edge_use(faces)
    open_edges = edges[counts == 1]
    if len(open_edges):
        at = verts[open_edges[0]].mean(axis=0)
        raise MeshError(f"{where}: the mesh is open: {len(open_edges)} edges border only one face "
                        f"(a hole, e.g. at ({at[0]:.4g}, {at[1]:.4g}, {at[2]:.4g})); close the "
                        f"surface (export a closed solid from the CAD, or fill the holes, e.g. "
                        f"trimesh.repair.fill_holes)")
    shared = edges[counts > 2]
    if len(shared):
        at = verts[shared[0]].mean(axis=0)
        raise MeshError(f"{where}: {len(shared)} edges join more than two faces (non-manifold, "
                        f"e.g. at ({at[0]:.4g}, {at[1]:.4g}, {at[2]:.4g})); give one closed "
                        f"surface per body, without internal or duplicated faces")
    if not mesh.is_winding_consistent:
        raise MeshError(f"{where}: the face winding is inconsistent (neighbouring faces wound "
                        f"opposite ways, so some normals point inward); fix the normals (e.g. "
                        f"trimesh.repair.fix_normals, or 'recalculate normals outside' in the "
                        f"CAD)")
    bodies = int(mesh.body_count)
    if bodies != 1:
        raise MeshError(f"{where}: {bodies} separate bodies; a hull is one closed body: join "
                        f"them (a boolean union in the CAD) or remove the extra ones")
    volume = float(mesh.volume)
    if not volume > 0:
        raise MeshError(f"{where}: the faces point inward (volume {volume:.4g} <= 0); flip them "
                        f"(trimesh: mesh.invert(); CAD: 'flip normals')")
    crossings = self_intersections(verts, faces)
    if len(crossings):
        at = verts[crossings[0, :2]].mean(axis=0)
        raise MeshError(f"{where}: the surface intersects itself ({len(crossings)} edge-face "
                        f"crossings, e.g. near ({at[0]:.4g}, {at[1]:.4g}, {at[2]:.4g})); mend "
                        f"it in the CAD (remove the overlapping faces, or export the solid after "
                        f"a boolean union of its bodies)")


def self_intersections(vertices: np.ndarray, faces: np.ndarray,
                       tol: float = 1e-6) -> np.ndarray:
    """Edges crossing faces they do not touch: rows (v0, v1, face) of the mesh's unique edges
    (v0, v1) that pass through the interior of ``face`` (neither end a vertex of it), both ends
    more than ``tol`` x the mesh size off the face's plane and the crossing that far inside the
    face (so the rounding of a float32 STL is no crossing). A closed
    surface without such crossings does not intersect itself (two faces that cut each other
    have an edge of one through the other). Broad phase: a uniform grid of cells of about the
    mean edge length; each edge tested against the faces whose cells it shares (Möller–Trumbore).
    """
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    edges = np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    lo_all = vertices.min(axis=0)
    size = float(np.ptp(vertices, axis=0).max()) or 1.0
    length = np.linalg.norm(vertices[edges[:, 1]] - vertices[edges[:, 0]], axis=1)
    cell = max(float(length.mean()), size / 200.0)

    def cells(lo, hi):
        i0 = np.floor((lo - lo_all) / cell).astype(np.int64)
        i1 = np.floor((hi - lo_all) / cell).astype(np.int64)
        return i0, i1

    def expand(i0, i1):
        """(item, cell key) for every cell of every item's box."""
        n = i1 - i0 + 1
        count = n.prod(axis=1)
        item = np.repeat(np.arange(len(i0)), count)
        local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        ny, nz = n[item, 1], n[item, 2]
        ix = i0[item, 0] + local // (ny * nz)
        iy = i0[item, 1] + (local // nz) % ny
        iz = i0[item, 2] + local % nz
        key = (ix * 1_000_003 + iy) * 1_000_003 + iz
        return item, key

    tri = vertices[faces]
    pad = tol * size
    seg = vertices[edges]
    boxes = [(tri.min(axis=1) - pad, tri.max(axis=1) + pad),
             (seg.min(axis=1) - pad, seg.max(axis=1) + pad)]
    def cell_count(lo, hi) -> int:
        i0, i1 = cells(lo, hi)
        return int((i1 - i0 + 1).prod(axis=1).sum())

    while True:   # a few huge faces would fill many cells: coarser cells until it is bounded
        total = sum(cell_count(lo, hi) for lo, hi in boxes)
        if total <= 20 * (len(faces) + len(edges)) + 1_000_000 or cell >= size:
            break
        cell *= 2.0
    f_item, f_key = expand(*cells(*boxes[0]))
    e_item, e_key = expand(*cells(*boxes[1]))
    order = np.argsort(f_key, kind="stable")
    f_item, f_key = f_item[order], f_key[order]
    start = np.searchsorted(f_key, e_key, side="left")
    stop = np.searchsorted(f_key, e_key, side="right")
    count = stop - start
    pair_e = np.repeat(e_item, count)
    pair_f = f_item[np.repeat(start, count) + np.arange(count.sum())
                    - np.repeat(np.cumsum(count) - count, count)]
    pairs = np.unique(pair_e * len(faces) + pair_f)
    pair_e, pair_f = pairs // len(faces), pairs % len(faces)
    # an edge touching the face (sharing a vertex) is not a crossing
    fv = faces[pair_f]
    ev = edges[pair_e]
    touching = (fv[:, :, None] == ev[:, None, :]).any(axis=(1, 2))
    pair_e, pair_f = pair_e[~touching], pair_f[~touching]
    if not len(pair_e):
        return np.zeros((0, 3), dtype=np.int64)
    p, q = vertices[edges[pair_e, 0]], vertices[edges[pair_e, 1]]
    a, b, c = (vertices[faces[pair_f, k]] for k in range(3))
    d = q - p
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    scale = np.linalg.norm(d, axis=1) * np.linalg.norm(np.cross(e1, e2), axis=1)
    ok = np.abs(det) > 1e-12 * np.maximum(scale, 1e-300)     # not parallel to the face
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p - a
    u = np.einsum("ij,ij->i", s, h) * inv
    qv = np.cross(s, e1)
    v = np.einsum("ij,ij->i", d, qv) * inv
    t = np.einsum("ij,ij->i", e2, qv) * inv
    # margins in length units: the ends off the face's plane, the crossing inside the face
    normal = np.cross(e1, e2)
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
    sp = np.einsum("ij,ij->i", p - a, normal)
    sq = np.einsum("ij,ij->i", q - a, normal)
    apart = (sp * sq < 0) & (np.minimum(np.abs(sp), np.abs(sq)) > tol * size)
    eps_b = tol * size / np.maximum(np.sqrt(np.linalg.norm(np.cross(e1, e2), axis=1)), 1e-300)
    hit = ok & apart & (t > 0) & (t < 1) & (u > eps_b) & (v > eps_b) & (u + v < 1 - eps_b)
    return np.column_stack([edges[pair_e[hit]], pair_f[hit]]).astype(np.int64)


# --------------------------------------------------------------------------------------------
# decomposition (cached)

def _coacd_version() -> str:
    try:
        from importlib.metadata import version
        return version("coacd")
    except Exception:  # pragma: no cover - not installed as a distribution
        return "unknown"


def _cache_root() -> Path:
    from models.hydrostatics import _cache_dir
    return _cache_dir() / "hull_parts"


def decompose(mesh, *, concavity: float | None = None, max_parts: int | None = None,
              sha256: str | None = None, cache_dir=None, label: str = "") -> dict:
    """Convex parts of ``mesh`` (its own coordinates) by CoACD: a dict with ``parts`` (list of
    (vertices, triangles), each the convex hull of a CoACD part; slivers below
    :data:`SLIVER_FRACTION` of the mesh volume dropped), ``concavity``, ``max_parts``,
    ``cache_file``, ``from_cache``, ``seconds``, ``dropped``. Cached by ``sha256`` (of the mesh
    file; default: of the mesh's vertices and faces) and the settings in ``cache_dir``
    (default ``$RIDGE_CACHE_DIR/hull_parts``); an unwritable cache is not an error."""
    import trimesh

    concavity = DEFAULT_CONCAVITY if concavity is None else float(concavity)
    if not (math.isfinite(concavity) and 0.01 <= concavity <= 1.0):
        raise MeshError(f"hull mesh {label}: concavity {concavity!r} must be in [0.01, 1]")
    if max_parts is not None and not (int(max_parts) == max_parts and 1 <= max_parts <= 1000):
        raise MeshError(f"hull mesh {label}: max_parts {max_parts!r} must be an integer in "
                        f"[1, 1000]")
    verts = np.ascontiguousarray(mesh.vertices, dtype=float)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    if sha256 is None:
        sha256 = hashlib.sha256(verts.tobytes() + faces.tobytes()).hexdigest()
    version = _coacd_version()
    settings = dict(concavity=concavity, max_parts=max_parts, coacd=version, seed=0,
                    preprocess="off", format=CACHE_FORMAT, version=CACHE_VERSION)
    tag = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]
    root = Path(cache_dir) if cache_dir is not None else _cache_root()
    cache_file = root / f"{sha256[:24]}_{tag}.npz"
    result = dict(concavity=concavity, max_parts=max_parts, coacd_version=version,
                  cache_file=str(cache_file), mesh_sha256=sha256)
    cached = _read_parts_cache(cache_file, sha256, settings)
    if cached is not None:
        result.update(parts=cached["parts"], dropped=cached["dropped"],
                      seconds=cached["seconds"], from_cache=True)
        return result
    import coacd

    coacd.set_log_level("error")
    t0 = time.perf_counter()
    raw = coacd.run_coacd(coacd.Mesh(verts, faces), threshold=concavity,
                          max_convex_hull=-1 if max_parts is None else int(max_parts),
                          preprocess_mode="off", seed=0)
    seconds = time.perf_counter() - t0
    total = float(mesh.volume)
    parts, dropped = [], 0
    for v, _ in raw:
        v = np.asarray(v, dtype=float)
        if len(v) < 4:
            dropped += 1
            continue
        try:
            hull = trimesh.convex.convex_hull(v)
        except Exception:  # qhull: flat or degenerate point set
            dropped += 1
            continue
        if not hull.volume > SLIVER_FRACTION * total:
            dropped += 1
            continue
        parts.append((np.asarray(hull.vertices, dtype=float),
                      np.asarray(hull.faces, dtype=np.int64)))
    if not parts:
        raise MeshError(f"hull mesh {label}: the convex decomposition gave no usable part")
    parts.sort(key=lambda p: (float(p[0][:, 0].mean()), float(p[0][:, 1].mean()),
                              float(p[0][:, 2].mean())))
    result.update(parts=parts, dropped=dropped, seconds=seconds, from_cache=False)
    _write_parts_cache(cache_file, sha256, settings, parts, dropped, seconds)
    return result


def _write_parts_cache(path: Path, sha256: str, settings: dict, parts, dropped, seconds):
    counts = np.array([[len(v), len(f)] for v, f in parts], dtype=np.int64)
    meta = json.dumps(dict(settings, mesh_sha256=sha256, dropped=dropped, seconds=seconds))
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(meta), counts=counts,
                                vertices=np.vstack([v for v, _ in parts]),
                                faces=np.vstack([f for _, f in parts]))
    except OSError:
        pass  # an unwritable cache folder: the parts stay in memory


def _read_parts_cache(path: Path, sha256: str, settings: dict):
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta.get("mesh_sha256") != sha256 or any(meta.get(k) != v
                                                        for k, v in settings.items()):
                return None
            counts, verts, faces = data["counts"], data["vertices"], data["faces"]
    except Exception:   # damaged or foreign file: decompose again (and overwrite it)
        return None
    parts, vi, fi = [], 0, 0
    for nv, nf in counts:
        parts.append((verts[vi:vi + nv].astype(float), faces[fi:fi + nf].astype(np.int64)))
        vi, fi = vi + nv, fi + nf
    return dict(parts=parts, dropped=int(meta.get("dropped", 0)),
                seconds=float(meta.get("seconds", 0.0)))


# --------------------------------------------------------------------------------------------
# placing in the ship body frame

_AXES = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0), "+z": (2, 1.0),
         "-z": (2, -1.0)}


def body_rotation(forward: str = "+x", up: str = "+z") -> np.ndarray:
    """R with rows the mesh's forward, port (up x forward) and up directions: body = R @ mesh."""
    for name, value in (("forward axis", forward), ("up axis", up)):
        if value not in _AXES:
            raise MeshError(f"hull mesh {name} {value!r} must be one of {', '.join(_AXES)}")
    fx, fs = _AXES[forward]
    ux, us = _AXES[up]
    if fx == ux:
        raise MeshError(f"hull mesh up axis {up!r} is along the forward axis {forward!r}")
    x = np.zeros(3)
    x[fx] = fs
    z = np.zeros(3)
    z[ux] = us
    return np.vstack([x, np.cross(z, x), z])


def _submerged(vertices: np.ndarray, faces: np.ndarray, waterline: float):
    """Volume and centroid of a closed mesh below z = waterline (body axes)."""
    from models.hydrostatics import _submerged_moments
    tri = vertices[faces].copy()
    tri[..., 2] -= waterline
    volume, moment = _submerged_moments(tri)
    volume = float(volume)
    centroid = moment / volume if volume > 0 else np.full(3, np.nan)
    return volume, centroid + np.array([0.0, 0.0, waterline])


def mesh_hull(path, *, units: str = "m", forward: str = "+x", up: str = "+z", cg=None,
              waterline: float | None = None, kg: float | None = None,
              concavity: float | None = None, max_parts: int | None = None,
              cache_dir=None, label: str | None = None,
              compare: bool = True) -> tuple[Hull, dict]:
    """The hull of one mesh file and its report (:func:`hull_report`): convex parts (contact)
    and the mesh (hydrostatics), both in the ship body frame (x to the bow, y to port, z up,
    metres, origin at the CG). ``cg`` (mesh coordinates and units) or, not given, the centre of
    buoyancy below ``waterline`` (mesh units, along ``up``) in x and y and ``kg`` [m] above the
    keel in z; with neither ``cg`` nor ``waterline`` the body frame's origin is the mesh's
    origin (``ridge hull`` without a frame). ``kg`` with ``cg`` must agree with it.
    ``compare``: the report compares the parts with the mesh (:func:`hull_report`; the union
    and the distances take seconds for a fine mesh)."""
    path = Path(path)
    label = label or repr(str(path))
    if units not in MESH_UNITS:
        raise MeshError(f"hull mesh {label}: units {units!r} must be one of "
                        f"{', '.join(MESH_UNITS)}")
    mesh = read_mesh(path)
    check_mesh(mesh, label)
    sha = file_sha256(path)
    dec = decompose(mesh, concavity=concavity, max_parts=max_parts, sha256=sha,
                    cache_dir=cache_dir, label=label)
    scale = MESH_UNITS[units]
    rot = body_rotation(forward, up)
    mv = (np.asarray(mesh.vertices, dtype=float) * scale) @ rot.T
    mf = np.asarray(mesh.faces, dtype=np.int64)
    keel = float(mv[:, 2].min())
    frame = "mesh"
    origin = np.zeros(3)
    if cg is not None:
        origin = (np.asarray(cg, dtype=float) * scale) @ rot.T
        frame = "cg"
        if kg is not None:
            size = float(np.ptp(mv, axis=0).max())
            if abs(origin[2] - keel - kg) > 1e-6 * size:
                raise MeshError(f"ship.kg = {kg:g} m, but ship.hull_cg puts the CG "
                                f"{origin[2] - keel:.6g} m above the keel of {label}; make "
                                f"them agree (or leave hull_cg unset: kg then places the CG)")
    elif waterline is not None:
        wl = float(waterline) * scale
        volume, centroid = _submerged(mv, mf, wl)
        if not volume > 0:
            raise MeshError(f"ship.hull_waterline = {waterline:g}: below the keel of {label} "
                            f"(lowest point {keel / scale:.6g} {units} along {up}); nothing is "
                            f"submerged")
        if kg is None:
            raise MeshError(f"hull mesh {label}: with a waterline and no CG, give kg (the CG's "
                            f"height above the keel)")
        origin = np.array([centroid[0], centroid[1], keel + float(kg)])
        frame = "cg"
    mesh_part = HullPart("mesh", mv - origin, mf, file=path.name)
    parts = [HullPart(f"part{i:03d}", (v * scale) @ rot.T - origin, f, file=f"part{i:03d}.obj")
             for i, (v, f) in enumerate(dec["parts"])]
    for part in parts:
        check_convex_closed(part.vertices, part.triangles, f"{part.name} of {label}")
    hull = Hull(parts, source=str(path), mesh=mesh_part)
    report = hull_report(hull, compare=compare)
    report.update(mesh_file=str(path), mesh_sha256=sha, units=units, forward_axis=forward,
                  up_axis=up, frame=frame, cg_in_mesh=((origin @ rot) / scale).tolist(),
                  decomposition={k: dec[k] for k in ("concavity", "max_parts", "coacd_version",
                                                     "cache_file", "from_cache", "seconds",
                                                     "dropped")})
    if waterline is not None:
        wl_body = float(waterline) * scale - origin[2]
        report["waterline"] = _waterline_figures(hull.mesh, wl_body)
    return hull, report


def _waterline_figures(mesh: HullPart, z: float) -> dict:
    """Draft, displacement volume and waterplane extent of the mesh at body height ``z``."""
    volume, centroid = _submerged(mesh.vertices, mesh.triangles, z)
    tri = mesh.vertices[mesh.triangles]
    # waterline extent: where edges cross z
    a, b = tri, np.roll(tri, -1, axis=1)
    crossing = (a[..., 2] - z) * (b[..., 2] - z) < 0
    t = np.where(crossing, (z - a[..., 2]) / np.where(crossing, b[..., 2] - a[..., 2], 1.0), 0)
    points = (a + t[..., None] * (b - a))[crossing]
    on = mesh.vertices[np.abs(mesh.vertices[:, 2] - z) < 1e-12]
    points = np.vstack([points, on]) if len(on) else points
    length = float(np.ptp(points[:, 0])) if len(points) else 0.0
    beam = float(np.ptp(points[:, 1])) if len(points) else 0.0
    return dict(z_body=z, draft=float(z - mesh.vertices[:, 2].min()), volume=volume,
                centre_of_buoyancy=centroid.tolist(), length=length, beam=beam)


# --------------------------------------------------------------------------------------------
# the report: parts against the mesh

def _largest_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                      batch: int = 256) -> float:
    """The largest distance of ``points`` from the surface (vertices, faces), exactly: each
    point's distance to a dense sample of the surface (a KD-tree) bounds its distance to the
    surface from above, so the points are taken in order of that bound and their exact distance
    (:func:`_closest_distance`) computed until the bound of the next ones is below the largest
    exact distance found."""
    from scipy.spatial import cKDTree

    dense = _surface_samples(vertices, faces, max(20_000, 2 * len(points)), seed=2,
                             all_vertices=True)
    bound = cKDTree(dense).query(points)[0]
    order = np.argsort(-bound)
    tri = vertices[faces]
    best = 0.0
    for start in range(0, len(order), batch):
        pick = order[start:start + batch]
        if bound[pick[0]] <= best:
            break
        best = max(best, float(_closest_distance(points[pick], tri).max()))
    return best


def _closest_distance(points: np.ndarray, tri: np.ndarray, chunk: int = 200_000) -> np.ndarray:
    """Distance of each point (P, 3) to the nearest triangle of ``tri`` (T, 3, 3), exact
    (closest point on each triangle by its Voronoi regions, Ericson 5.1.5), in chunks."""
    out = np.empty(len(points))
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac = b - a, c - a
    step = max(1, chunk // max(len(tri), 1))
    with np.errstate(divide="ignore", invalid="ignore"):   # degenerate regions are masked out
        for s in range(0, len(points), step):
            out[s:s + step] = _closest_chunk(points[s:s + step], a, b, c, ab, ac)
    return out


def _closest_chunk(points, a, b, c, ab, ac) -> np.ndarray:
    """Distances of ``points`` (P, 3) to the nearest of the triangles (a, b, c)."""
    p = points[:, None, :]
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = va + vb + vc
    v = vb / denom
    w = vc / denom
    q = a + v[..., None] * ab + w[..., None] * ac          # inside the face
    # edges
    t_ab = d1 / (d1 - d3)
    t_ac = d2 / (d2 - d6)
    t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    q = np.where(e_bc[..., None], b + t_bc[..., None] * (c - b), q)
    q = np.where(e_ac[..., None], a + t_ac[..., None] * ac, q)
    q = np.where(e_ab[..., None], a + t_ab[..., None] * ab, q)
    # vertices
    q = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, q)
    q = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, q)
    q = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, q)
    dist = np.linalg.norm(p - q, axis=-1)
    return np.nanmin(dist, axis=1)


def _surface_samples(vertices, faces, count: int, seed: int = 0,
                     all_vertices: bool = False) -> np.ndarray:
    """The vertices (at most ``count`` of them, a seeded choice, unless ``all_vertices``) and
    ``count`` area-weighted random points of a surface (seeded)."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    if len(vertices) > count and not all_vertices:
        vertices = vertices[np.sort(rng.choice(len(vertices), size=count, replace=False))]
    pick = rng.choice(len(faces), size=count, p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    pts = ((1 - s)[:, None] * tri[pick, 0] + (s * (1 - r2))[:, None] * tri[pick, 1]
           + (s * r2)[:, None] * tri[pick, 2])
    return np.vstack([vertices, pts])


def union_of_parts(hull: Hull):
    """The union of the hull's convex parts as one trimesh (manifold3d's boolean union)."""
    import trimesh

    meshes = [trimesh.Trimesh(p.vertices, p.triangles, process=False) for p in hull.parts]
    if len(meshes) == 1:
        return meshes[0]
    return trimesh.boolean.union(meshes, engine="manifold")


def hull_report(hull: Hull, samples: int = 4000, *, compare: bool = True) -> dict:
    """Figures of a mesh hull's parts against its mesh: part count, each part's volume and
    vertices, the mesh's size; with ``compare`` also the union of the parts (volume, surface)
    against the mesh, the overlap of the parts (sum of volumes - union) and the largest distance
    of the union's surface from the mesh's surface and back, over up to ``samples`` of their
    vertices and ``samples`` area-weighted points each (metres, body frame)."""
    mesh = hull.mesh
    if mesh is None:
        raise ValueError("hull_report: the hull has no mesh")
    import trimesh

    m = trimesh.Trimesh(mesh.vertices, mesh.triangles, process=False)
    part_volumes = [p.volume for p in hull.parts]
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    report = dict(
        part_count=len(hull.parts),
        parts=[dict(name=p.name, volume=v, vertices=len(p.vertices),
                    centroid=p.centroid.tolist()) for p, v in zip(hull.parts, part_volumes)],
        mesh=dict(faces=len(mesh.triangles), vertices=len(mesh.vertices), volume=float(m.volume),
                  surface=float(m.area), bounds=[lo.tolist(), hi.tolist()],
                  length=float(hi[0] - lo[0]), beam=float(hi[1] - lo[1]),
                  depth=float(hi[2] - lo[2])),
        parts_volume_sum=float(sum(part_volumes)))
    if not compare:
        return report
    union = union_of_parts(hull)
    uv, uf = np.asarray(union.vertices, dtype=float), np.asarray(union.faces, dtype=np.int64)
    to_mesh = _largest_distance(_surface_samples(uv, uf, samples), mesh.vertices,
                                mesh.triangles)
    to_parts = _largest_distance(_surface_samples(mesh.vertices, mesh.triangles, samples, seed=1),
                                 uv, uf)
    size = float(np.ptp(mesh.vertices, axis=0).max())
    report.update(
        union=dict(volume=float(union.volume), surface=float(union.area),
                   volume_ratio=float(union.volume / m.volume),
                   surface_ratio=float(union.area / m.area)),
        overlap_volume=float(sum(part_volumes) - union.volume),
        max_distance_parts_to_mesh=to_mesh, max_distance_mesh_to_parts=to_parts,
        max_distance_relative=max(to_mesh, to_parts) / size)
    return report


def report_text(report: dict) -> str:
    """The report as a few lines of text (metres, m², m³)."""
    m = report["mesh"]
    dec = report.get("decomposition", {})
    lines = [
        f"hull mesh {report.get('mesh_file', '')} (sha256 {report.get('mesh_sha256', '')[:16]}"
        f"...): {m['faces']} faces, {m['vertices']} vertices; units {report.get('units', 'm')}, "
        f"forward {report.get('forward_axis', '+x')}, up {report.get('up_axis', '+z')}",
        f"  mesh: volume {m['volume']:.6g} m3, surface {m['surface']:.6g} m2, length "
        f"{m['length']:.4g} m, beam {m['beam']:.4g} m, depth {m['depth']:.4g} m",
        f"  convex parts: {report['part_count']} (CoACD {dec.get('coacd_version', '?')}, "
        f"concavity {dec.get('concavity', float('nan')):g}, max parts "
        f"{dec.get('max_parts') or 'no limit'}; "
        + ("from the cache" if dec.get("from_cache") else
           f"decomposed in {dec.get('seconds', 0.0):.1f} s")
        + (f"; {dec['dropped']} slivers dropped" if dec.get("dropped") else "") + ")",
    ]
    if "union" in report:
        u = report["union"]
        lines += [
            f"  union of parts: volume {u['volume']:.6g} m3 "
            f"({100 * (u['volume_ratio'] - 1):+.3f} % of the mesh), surface "
            f"{u['surface']:.6g} m2 ({100 * (u['surface_ratio'] - 1):+.3f} %); parts overlap "
            f"{report['overlap_volume']:.4g} m3",
            f"  largest distance: parts' surface from the mesh "
            f"{report['max_distance_parts_to_mesh']:.4g} m, mesh from the parts' surface "
            f"{report['max_distance_mesh_to_parts']:.4g} m "
            f"({100 * report['max_distance_relative']:.3f} % of the hull's size)",
        ]
    if report.get("frame") == "cg":
        cg = report["cg_in_mesh"]
        lines.append(f"  body frame: origin at the CG, mesh coordinates ({cg[0]:.6g}, {cg[1]:.6g}, "
                     f"{cg[2]:.6g}) {report.get('units', 'm')}")
    else:
        lines.append("  body frame: the mesh's origin (no CG or waterline given)")
    if "waterline" in report:
        w = report["waterline"]
        lines.append(f"  at the waterline: draft {w['draft']:.4g} m, displacement "
                     f"{w['volume']:.6g} m3, waterline length {w['length']:.4g} m, beam "
                     f"{w['beam']:.4g} m")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# the scene's mesh hull

_SCENE_HULLS: dict[tuple, tuple[Hull, dict]] = {}


def _scene_key(ship) -> tuple:
    path = Path(ship.hull)
    return (file_sha256(path), str(path), ship.hull_units, ship.hull_forward_axis,
            ship.hull_up_axis, ship.hull_cg, ship.hull_waterline, float(ship.kg),
            ship.hull_concavity, ship.subpart_count)


def scene_mesh_hull(ship, *, with_report: bool = False):
    """The hull of a scene whose ``ship.hull`` is a mesh file (:func:`mesh_hull` with the
    scene's ``hull_*`` fields, ``kg`` and ``subpart_count`` as the most parts), once per
    process and mesh content; ``with_report``: (hull, the full report, as ``ridge hull``
    prints it: the parts compared with the mesh). Warns when the scene's ``waterline_length``, ``beam`` or
    ``hull_depth`` (used by the resistance models and defaults) differ from the mesh's by more
    than 5 %."""
    key = _scene_key(ship) + (with_report,)
    if key not in _SCENE_HULLS:
        hull, report = mesh_hull(
            ship.hull, units=ship.hull_units or "m", forward=ship.hull_forward_axis or "+x",
            up=ship.hull_up_axis or "+z", cg=ship.hull_cg, waterline=ship.hull_waterline,
            kg=float(ship.kg), concavity=ship.hull_concavity, max_parts=ship.subpart_count,
            label=f"ship.hull = {str(ship.hull)!r}", compare=with_report)
        _warn_dimensions(ship, report)
        _SCENE_HULLS[key] = (hull, report)
    hull, report = _SCENE_HULLS[key]
    return (hull, report) if with_report else hull


def _warn_dimensions(ship, report: dict) -> None:
    import warnings
    m = report["mesh"]
    pairs = [("hull_depth", float(ship.hull_depth), m["depth"], "keel to top")]
    if "waterline" in report:
        w = report["waterline"]
        pairs += [("waterline_length", float(ship.waterline_length), w["length"],
                   "at hull_waterline"),
                  ("beam", float(ship.beam), w["beam"], "at hull_waterline")]
    for name, given, measured, where in pairs:
        if measured > 0 and abs(given - measured) > 0.05 * measured:
            warnings.warn(f"ship.{name} = {given:g} m, but the mesh hull measures {measured:.4g} m "
                          f"({where}); the resistance models and defaults use ship.{name}",
                          stacklevel=3)


# --------------------------------------------------------------------------------------------
# a hull of convex parts as one mesh, and the outputs of `ridge hull`

def hull_to_mesh(hull: Hull):
    """One closed mesh (trimesh) of a hull of convex parts: the convex hull of all their
    vertices when that is their union (the parametric hull is convex as a whole), otherwise
    their boolean union (manifold3d)."""
    import trimesh

    points = np.vstack([p.vertices for p in hull.parts])
    total = sum(p.volume for p in hull.parts)
    convex = trimesh.convex.convex_hull(points)
    if abs(convex.volume - total) <= 1e-9 * total:
        return convex
    return union_of_parts(hull)


def parametric_hull_mesh(params=None):
    """The parametric hull (:func:`models.hull.build_hull_parts`; default: Table 9) as one
    closed mesh (trimesh) in its construction frame: x forward from the transom, y to port, z up
    from the design waterline, metres (so ``hull_waterline = 0`` and ``kg`` place its CG where
    the parametric hull has it)."""
    from models.hull import HullParameters, _design_lcb, build_hull_parts
    params = params or HullParameters()
    hull = build_hull_parts(params)
    lcg = _design_lcb(params) if math.isnan(params.lcg) else params.lcg
    mesh = hull_to_mesh(hull)
    mesh.apply_translation([lcg, 0.0, -params.design_draft + params.kg])
    return mesh


def write_hull_outputs(hull: Hull, report: dict, out_dir) -> list[Path]:
    """``ridge hull``'s files in ``out_dir``: ``parts.vtp`` (the convex parts, cell data
    ``part``), ``mesh.vtp`` (the mesh), ``parts.png`` (side, bottom and 3-D views of the parts
    over the mesh's outline), ``parts/`` (the parts as OBJ files with ``hull_parts.txt``, a hull
    folder a scene can name), ``report.txt`` and ``report.json``. Returns the paths."""
    from dem_core.io.atomic import json_clean
    from dem_core.io.vtk import write_surface
    from models.hull import write_hull
    from ridge_plots.hull import plot_parts

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    verts, tris, owner = hull.concatenated()
    written = [write_surface(out_dir / "parts.vtp", verts, tris,
                             cell_data={"part": owner.astype(np.int64)})]
    written.append(write_surface(out_dir / "mesh.vtp", hull.mesh.vertices, hull.mesh.triangles))
    written.append(plot_parts(hull, out_dir / "parts.png", title=Path(report.get(
        "mesh_file", "hull")).name))
    written.append(write_hull(hull, out_dir / "parts"))
    with atomic_path(out_dir / "report.txt") as tmp:
        tmp.write_text(report_text(report), encoding="utf-8")
    written.append(out_dir / "report.txt")
    with atomic_path(out_dir / "report.json") as tmp:
        tmp.write_text(json.dumps(json_clean(report), indent=2) + "\n", encoding="utf-8")
    written.append(out_dir / "report.json")
    return written
