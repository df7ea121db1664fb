"""VTK XML output for ParaView, with no dependency beyond numpy.

- :func:`write_particles` — all rubble pieces of one frame, in the world frame, either as
  ``.vtp`` PolyData of triangles (cell = triangle) or as ``.vtu`` UnstructuredGrid with one
  VTK_POLYHEDRON cell per body (cell = body). Data: ``body_id`` and ``velocity`` /
  ``velocity_magnitude`` (m/s) of the body, on points and on cells.
- :func:`write_surface` — a structure (punch, hull subparts) as ``.vtp`` PolyData of triangles.
- :func:`write_pvd` / :class:`VtkSeries` — a ``.pvd`` collection indexing frames by simulated
  time (s), so ParaView opens the series with a time slider.

Data are written inline as ASCII (``format="ascii"``) with ``precision`` significant digits
(17 = exact float64 round trip). Every file is written atomically (``dem_core.io.atomic``).
Geometry follows ``dem_core.engine.geometry``: flat ``vertices`` (NV, 3) in each body's frame,
``vert_offset`` (B+1,), ``triangles`` (NT, 3) global vertex indices, ``tri_offset`` (B+1,);
quaternions (w, x, y, z), unit, body to world.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Sequence
from xml.sax.saxutils import quoteattr

import numpy as np

from dem_core.io.atomic import atomic_path

__all__ = ["VtkSeries", "rotate_to_world", "write_particles", "write_pvd", "write_surface"]

VTK_POLYHEDRON = 42
_TYPE_NAMES = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float32",
               np.dtype(np.int64): "Int64", np.dtype(np.int32): "Int32",
               np.dtype(np.uint8): "UInt8"}


def rotate_to_world(vertices, vert_offset, position, quaternion) -> np.ndarray:
    """World coordinates (NV, 3) of body-frame ``vertices``: x_w = R(q_i) x_b + position_i."""
    vertices = np.asarray(vertices, dtype=np.float64)
    vert_offset = np.asarray(vert_offset, dtype=np.int64)
    position = np.asarray(position, dtype=np.float64)
    q = np.asarray(quaternion, dtype=np.float64)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    rot = np.empty((q.shape[0], 3, 3))
    rot[:, 0, 0] = 1 - 2 * (y * y + z * z)
    rot[:, 0, 1] = 2 * (x * y - w * z)
    rot[:, 0, 2] = 2 * (x * z + w * y)
    rot[:, 1, 0] = 2 * (x * y + w * z)
    rot[:, 1, 1] = 1 - 2 * (x * x + z * z)
    rot[:, 1, 2] = 2 * (y * z - w * x)
    rot[:, 2, 0] = 2 * (x * z - w * y)
    rot[:, 2, 1] = 2 * (y * z + w * x)
    rot[:, 2, 2] = 1 - 2 * (x * x + y * y)
    owner = np.repeat(np.arange(q.shape[0]), np.diff(vert_offset))
    return np.einsum("nij,nj->ni", rot[owner], vertices) + position[owner]


def _data_array(name: str, values, precision: int, indent: str = "        ") -> str:
    arr = np.asarray(values)
    if arr.dtype.kind == "b":
        arr = arr.astype(np.uint8)
    elif arr.dtype.kind in "iu" and arr.dtype not in _TYPE_NAMES:
        arr = arr.astype(np.int64)
    elif arr.dtype.kind == "f" and arr.dtype not in _TYPE_NAMES:
        arr = arr.astype(np.float64)
    if arr.dtype not in _TYPE_NAMES:
        raise ValueError(f"{name}: VTK data must be numeric, got dtype {arr.dtype}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: VTK data contains non-finite values")
    components = 1 if arr.ndim == 1 else int(np.prod(arr.shape[1:]))
    flat = arr.reshape(-1)
    if arr.dtype.kind == "f":
        text = " ".join(np.char.mod(f"%.{precision}g", flat).tolist())
    else:
        text = " ".join(map(str, flat.tolist()))
    ncomp = f' NumberOfComponents="{components}"' if components != 1 else ""
    return (f'{indent}<DataArray type="{_TYPE_NAMES[arr.dtype]}" Name={quoteattr(name)}{ncomp} '
            f'format="ascii">{text}</DataArray>\n')


def _data_block(tag: str, data: Mapping[str, np.ndarray] | None, count: int, precision: int,
                what: str) -> str:
    if not data:
        return f"      <{tag}/>\n"
    parts = [f"      <{tag}>\n"]
    for name, values in data.items():
        values = np.asarray(values)
        if values.shape[0] != count:
            raise ValueError(f"{what} {name!r}: needs {count} rows, got shape {values.shape}")
        parts.append(_data_array(name, values, precision))
    parts.append(f"      </{tag}>\n")
    return "".join(parts)


def _write_text(path: Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
    return path


def _header(kind: str) -> str:
    return ('<?xml version="1.0"?>\n'
            f'<VTKFile type="{kind}" version="1.0" byte_order="LittleEndian" '
            'header_type="UInt64">\n')


def _check_triangles(points: np.ndarray, triangles: np.ndarray) -> None:
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"vertices: must have shape (NV, 3), got {points.shape}")
    if triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError(f"triangles: must have shape (NT, 3), got {triangles.shape}")
    if triangles.size and (triangles.min() < 0 or triangles.max() >= points.shape[0]):
        raise ValueError(f"triangles: vertex indices must be in [0, {points.shape[0] - 1}]")


def _polydata_text(points, triangles, point_data, cell_data, precision) -> str:
    points = np.asarray(points, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    _check_triangles(points, triangles)
    n_points, n_tri = points.shape[0], triangles.shape[0]
    return "".join([
        _header("PolyData"), "  <PolyData>\n",
        f'    <Piece NumberOfPoints="{n_points}" NumberOfVerts="0" NumberOfLines="0" '
        f'NumberOfStrips="0" NumberOfPolys="{n_tri}">\n',
        _data_block("PointData", point_data, n_points, precision, "point data"),
        _data_block("CellData", cell_data, n_tri, precision, "cell data"),
        "      <Points>\n", _data_array("Points", points, precision), "      </Points>\n",
        "      <Polys>\n",
        _data_array("connectivity", triangles.reshape(-1), precision),
        _data_array("offsets", 3 * np.arange(1, n_tri + 1, dtype=np.int64), precision),
        "      </Polys>\n", "    </Piece>\n  </PolyData>\n</VTKFile>\n"])


def write_surface(path, vertices, triangles, *, point_data: Mapping | None = None,
                  cell_data: Mapping | None = None, precision: int = 17) -> Path:
    """Write a triangle surface (world frame, m) as ``.vtp`` PolyData; returns the path.

    point_data / cell_data: name -> array with one row per vertex / triangle.
    """
    path = Path(path)
    if path.suffix != ".vtp":
        raise ValueError(f"path: a surface is written as .vtp, got {path.name!r}")
    return _write_text(path, _polydata_text(vertices, triangles, point_data, cell_data, precision))


def write_particles(path, vertices, vert_offset, triangles, tri_offset, position, quaternion,
                    velocity=None, *, body_id=None, body_data: Mapping | None = None,
                    precision: int = 17) -> Path:
    """Write all bodies of one frame, moved to the world frame; returns the path.

    ``.vtp``: PolyData, one cell per triangle. ``.vtu``: UnstructuredGrid, one VTK_POLYHEDRON
    cell per body (its triangles are the faces). Point and cell data always include
    ``body_id`` (default 0..B-1) and, when ``velocity`` (B, 3) m/s is given, ``velocity`` and
    ``velocity_magnitude``. Extra ``body_data`` (name -> array with one row per body) is spread
    onto points and cells the same way.
    """
    path = Path(path)
    if path.suffix not in (".vtp", ".vtu"):
        raise ValueError(f"path: particles are written as .vtp or .vtu, got {path.name!r}")
    vert_offset = np.asarray(vert_offset, dtype=np.int64)
    tri_offset = np.asarray(tri_offset, dtype=np.int64)
    n_bodies = vert_offset.shape[0] - 1
    if tri_offset.shape != vert_offset.shape:
        raise ValueError(f"tri_offset: must have shape ({n_bodies + 1},) like vert_offset")
    position = np.asarray(position, dtype=np.float64)
    quaternion = np.asarray(quaternion, dtype=np.float64)
    if position.shape != (n_bodies, 3) or quaternion.shape != (n_bodies, 4):
        raise ValueError(f"position/quaternion: need shapes ({n_bodies}, 3) and ({n_bodies}, 4)")
    points = rotate_to_world(vertices, vert_offset, position, quaternion)
    triangles = np.asarray(triangles, dtype=np.int64)
    _check_triangles(points, triangles)

    per_body: dict[str, np.ndarray] = {
        "body_id": np.arange(n_bodies, dtype=np.int64) if body_id is None
        else np.asarray(body_id, dtype=np.int64)}
    if velocity is not None:
        velocity = np.asarray(velocity, dtype=np.float64)
        per_body["velocity"] = velocity
        per_body["velocity_magnitude"] = np.linalg.norm(velocity, axis=1)
    per_body.update({k: np.asarray(v) for k, v in (body_data or {}).items()})
    for name, values in per_body.items():
        if values.shape[0] != n_bodies:
            raise ValueError(f"{name}: needs one row per body ({n_bodies}), got {values.shape}")
    point_owner = np.repeat(np.arange(n_bodies), np.diff(vert_offset))
    point_values = {k: v[point_owner] for k, v in per_body.items()}

    if path.suffix == ".vtp":
        tri_owner = np.repeat(np.arange(n_bodies), np.diff(tri_offset))
        cell_values = {k: v[tri_owner] for k, v in per_body.items()}
        return _write_text(path, _polydata_text(points, triangles, point_values, cell_values,
                                                precision))

    # .vtu: polyhedron cells. connectivity = the cell's points; faces = per cell
    # [n_faces, 3, a, b, c, 3, ...]; faceoffsets = end of each cell's block in faces.
    n_tri = np.diff(tri_offset)
    connectivity = np.arange(points.shape[0], dtype=np.int64)
    offsets = vert_offset[1:]
    block = 1 + 4 * n_tri
    face_offsets = np.cumsum(block)
    faces = np.empty(int(face_offsets[-1]) if n_bodies else 0, dtype=np.int64)
    starts = face_offsets - block
    faces[starts] = n_tri
    tri_rows = np.repeat(starts + 1, n_tri) + 4 * (np.arange(triangles.shape[0])
                                                   - np.repeat(tri_offset[:-1], n_tri))
    faces[tri_rows] = 3
    for k in range(3):
        faces[tri_rows + 1 + k] = triangles[:, k]
    text = "".join([
        _header("UnstructuredGrid"), "  <UnstructuredGrid>\n",
        f'    <Piece NumberOfPoints="{points.shape[0]}" NumberOfCells="{n_bodies}">\n',
        _data_block("PointData", point_values, points.shape[0], precision, "point data"),
        _data_block("CellData", per_body, n_bodies, precision, "cell data"),
        "      <Points>\n", _data_array("Points", points, precision), "      </Points>\n",
        "      <Cells>\n",
        _data_array("connectivity", connectivity, precision),
        _data_array("offsets", offsets, precision),
        _data_array("types", np.full(n_bodies, VTK_POLYHEDRON, dtype=np.uint8), precision),
        _data_array("faces", faces, precision),
        _data_array("faceoffsets", face_offsets.astype(np.int64), precision),
        "      </Cells>\n", "    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n"])
    return _write_text(path, text)


def write_pvd(path, entries: Sequence[tuple[float, str | os.PathLike, int]]) -> Path:
    """Write a ``.pvd`` collection: entries (time s, file, part) with files relative to it."""
    path = Path(path)
    if path.suffix != ".pvd":
        raise ValueError(f"path: a collection is written as .pvd, got {path.name!r}")
    lines = [_header("Collection").replace(' header_type="UInt64"', ""), "  <Collection>\n"]
    for time, file, part in entries:
        time = float(time)
        if not np.isfinite(time):
            raise ValueError(f"time: must be finite (s), got {time}")
        file = Path(file)
        rel = os.path.relpath(file, path.parent) if file.is_absolute() else str(file)
        lines.append(f'    <DataSet timestep="{time!r}" group="" part="{int(part)}" '
                     f'file={quoteattr(Path(rel).as_posix())}/>\n')
    lines.append("  </Collection>\n</VTKFile>\n")
    return _write_text(path, "".join(lines))


class VtkSeries:
    """A time series of frames in ``directory``: ``<name>_particles_<k>.vtp|vtu`` and
    ``<name>_<structure>_<k>.vtp``, indexed by ``<name>.pvd`` (rewritten atomically after each
    frame, so an interrupted run leaves a valid collection). Use as a context manager or call
    :meth:`write_frame` repeatedly."""

    def __init__(self, directory, name: str, *, particle_format: str = "vtp",
                 precision: int = 17):
        if particle_format not in ("vtp", "vtu"):
            raise ValueError(f"particle_format: must be 'vtp' or 'vtu', got {particle_format!r}")
        self.directory = Path(directory)
        self.name = name
        self.particle_format = particle_format
        self.precision = precision
        self.entries: list[tuple[float, str, int]] = []
        self.frame_count = 0
        self._parts: list[str] = []

    @property
    def pvd_path(self) -> Path:
        return self.directory / f"{self.name}.pvd"

    def _part(self, label: str) -> int:
        if label not in self._parts:
            self._parts.append(label)
        return self._parts.index(label)

    def write_frame(self, time: float, *, particles: Mapping | None = None,
                    structures: Mapping[str, tuple] | None = None) -> list[Path]:
        """Write one frame at simulated ``time`` (s).

        particles: keyword arguments of :func:`write_particles` (without path).
        structures: label -> (world vertices (n, 3), triangles (m, 3)) or (vertices, triangles,
        cell_data dict).
        """
        if self.entries and float(time) < self.entries[-1][0]:
            raise ValueError(f"time: frames must be in time order, got {time} after "
                             f"{self.entries[-1][0]}")
        k = self.frame_count
        written = []
        if particles is not None:
            p = self.directory / f"{self.name}_particles_{k:06d}.{self.particle_format}"
            write_particles(p, precision=self.precision, **particles)
            self.entries.append((float(time), p.name, self._part("particles")))
            written.append(p)
        for label, surface in (structures or {}).items():
            vertices, triangles, *rest = surface
            p = self.directory / f"{self.name}_{label}_{k:06d}.vtp"
            write_surface(p, vertices, triangles, cell_data=rest[0] if rest else None,
                          precision=self.precision)
            self.entries.append((float(time), p.name, self._part(label)))
            written.append(p)
        self.frame_count += 1
        write_pvd(self.pvd_path, self.entries)
        return written

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
