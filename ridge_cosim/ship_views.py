"""A ship run you can look at (issue 31 part 2): the hull and the rubble of a ship run as a
ParaView series, bottom and side views at chosen moments, and an animation of the bottom view.

:class:`ViewOptions` says what to write; :func:`ridge_cosim.ship_run.run_ship` (``views=``) binds a
:class:`ShipRecorder` to the run's DEM world and feeds it the run's states:

* monolithic: the ridge element's DEM world in the same process, read after every step it is
  asked for (the state is only read: the run is bit for bit the run without it);
* cosim (fmpy master): the ridge FMU's own state, taken with fmi2GetFMUstate and
  fmi2SerializeFMUstate at the communication points it is asked for (the FMU's npz archive of
  its DEM state: positions, orientations and velocities of the pieces and the hull's pose); the
  geometry of the pieces and of the hull is the same world built in this process from the same
  scene and ridge file. libcosim (``osp``) gives no access to an FMU's state: refused.

Outputs (all written into the folders/paths given, which the CLI stages and moves into place
together, :class:`ridge_cli.outputs.Outputs`):

* ``vtk_dir``: ``<scene>_ship.pvd`` indexing by simulated time ``<scene>_ship_particles_<k>.vtp``
  (the rubble, world frame, with ``body_id``, ``velocity`` and ``velocity_magnitude`` as
  ``ridge build --vtk`` writes it) and ``<scene>_ship_hull_<k>.vtp`` (the hull's surface at its
  pose: the mesh of a hull from one mesh, else its convex parts with the cell data ``part``).
  Frames at step 0, every ``every`` steps (DEM steps in the monolithic run, communication steps
  in cosim) and at the last step. The arrays are VTK's inline binary encoding (base64 of the
  little-endian values after a UInt64 byte count, exact float64), so a frame costs a copy, not
  the printing of every number; the topology and ``body_id`` are encoded once per run.
* ``views_dir``: one PNG per moment, the side view (x-z, seen from -y) over the bottom view
  (x-y, seen from below: +y points down), equal aspect, axes in m, the rubble coloured by the
  depth of each piece's centre below the waterline or by its speed (``color``), the hull filled
  grey with its outline, one colour bar, the moment and the ship's speed in the title:
  ``t_<time>.png`` for each requested time (the first output row at or after it),
  ``min_speed.png`` (the row of least surge speed: the CSV's minimum) and ``end.png`` (the last
  row), and ``views.json`` listing them.
* ``min_speed_bottom``: the bottom view alone (no side view) at the row of least surge speed,
  one PNG at that path (``ridge demo``'s ``bottom_view_min_speed.png``); drawn from the same
  snapshot as ``min_speed.png``, nothing else written.
* ``animation``: the bottom view at every frame (the VTK frame times), ``.gif`` (pillow, no
  ffmpeg needed; one palette of 255 colours for all frames, taken from the first, middle and
  last, no dithering: the views are flat colours) or ``.mp4`` (imageio-ffmpeg), ``fps`` frames
  per second, ``ANIMATION_DPI`` dots per inch.

The axes' limits and the colour scale are the same in every picture of a run (the union of
what is drawn; speed: 0 to the 99th percentile).
"""
from __future__ import annotations

import base64
import json
import math
import os
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

__all__ = ["ANIMATION_SUFFIXES", "VIEW_COLORS", "ShipRecorder", "Snapshot", "ViewOptions",
           "parse_view_times"]

VIEW_COLORS = ("depth", "speed")
ANIMATION_SUFFIXES = (".gif", ".mp4")
#: default frame interval in DEM steps when the scene's output.vtk_every is 0: 0.35 s of
#: ship_small (dt 1.74e-4 s), where a frame costs ~25 ms CPU against ~2.4 s of DEM steps
DEFAULT_FRAME_STEPS = 2000
#: default frames per second of the animation: with DEFAULT_FRAME_STEPS the pace of 1000 steps
#: at 10 frames/s (ship_small: 1.7 times real time)
DEFAULT_FPS = 5.0
#: resolution of the animation's frames (the views are drawn at 120 dpi)
ANIMATION_DPI = 90


def parse_view_times(text: str) -> tuple[float, ...]:
    """'1,2.5' -> (1.0, 2.5); ValueError (the message names --view-times) otherwise."""
    try:
        times = tuple(float(item) for item in text.split(",") if item.strip())
    except ValueError:
        raise ValueError(f"--view-times: {text!r} is not a comma-separated list of times in s "
                         f"(e.g. 1,2.5)") from None
    if not times:
        raise ValueError(f"--view-times: {text!r} names no time (e.g. 1,2.5)")
    bad = [t for t in times if not (math.isfinite(t) and t >= 0.0)]
    if bad:
        raise ValueError(f"--view-times: times must be finite and >= 0 s, got {bad[0]!r}")
    return tuple(sorted(set(times)))


@dataclass
class ViewOptions:
    """What a ship run writes to be looked at (module docstring). Paths are where to write
    (the CLI passes its staged temporaries)."""

    vtk_dir: Path | None = None
    every: int | None = None          # steps between frames; None: scene output.vtk_every
    views_dir: Path | None = None
    view_times: tuple = ()
    color: str = "depth"
    animation: Path | None = None     # .gif or .mp4
    fps: float = DEFAULT_FPS
    min_speed_bottom: Path | None = None  # PNG: the bottom view alone at the minimum speed

    @property
    def wanted(self) -> bool:
        return any(p is not None for p in (self.vtk_dir, self.views_dir, self.animation,
                                           self.min_speed_bottom))

    @property
    def rows_wanted(self) -> bool:
        """Whether the output rows are looked at (the minimum speed, the asked times)."""
        return self.views_dir is not None or self.min_speed_bottom is not None

    def check(self, end_time: float) -> None:
        """ValueError naming the option for values that cannot work (before the run)."""
        if self.color not in VIEW_COLORS:
            raise ValueError(f"--view-color: {self.color!r} must be one of "
                             f"{', '.join(VIEW_COLORS)}")
        if self.every is not None and not (isinstance(self.every, (int, np.integer))
                                           and self.every >= 1):
            raise ValueError(f"--vtk-every: must be an integer >= 1 (steps), got {self.every!r}")
        if not (math.isfinite(self.fps) and 0.0 < self.fps <= 100.0):
            raise ValueError(f"--animation-fps: must be in (0, 100] frames/s, got {self.fps!r}")
        late = [t for t in self.view_times if t > end_time * (1 + 1e-12)]
        if late:
            raise ValueError(f"--view-times: {late[0]:g} s is after the run's end "
                             f"({end_time:g} s: ship.max_time or --max-time)")
        if self.animation is not None:
            suffix = Path(self.animation).suffix.lower()
            if suffix not in ANIMATION_SUFFIXES:
                raise ValueError(f"--animation: expected a file ending in .gif or .mp4, got "
                                 f"{str(self.animation)!r}")
            check_animation_writer(suffix)


def check_animation_writer(suffix: str) -> None:
    """ValueError naming --animation when the package that writes ``suffix`` is missing."""
    try:
        import imageio  # noqa: F401
    except ImportError:
        raise ValueError("--animation: needs the package imageio (pip install imageio)") \
            from None
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ValueError("--animation: an .mp4 needs the package imageio-ffmpeg (pip "
                             "install imageio-ffmpeg); a .gif needs only imageio") from None


@dataclass
class Snapshot:
    """The rubble and the hull at one moment (world frame, SI)."""

    time: float
    vx: float
    position: np.ndarray      # (n, 3) piece centres
    quaternion: np.ndarray    # (n, 4) wxyz
    velocity: np.ndarray      # (n, 3)
    hull_position: np.ndarray  # (3,) the CG
    hull_quaternion: np.ndarray  # (4,)


def _rotation(q) -> np.ndarray:
    from dem_core.engine.quaternion import quaternion_to_matrix
    return np.asarray(quaternion_to_matrix(np.asarray(q, dtype=float)[None, :]))[0]


def _rotate(points, q, shift) -> np.ndarray:
    return points @ _rotation(q).T + np.asarray(shift, dtype=float)


_VTK_TYPES = {np.dtype("<f8"): "Float64", np.dtype("<i8"): "Int64"}


def _vtk_array(name: str, values) -> str:
    """One DataArray, inline binary: base64 of the UInt64 byte count and the values."""
    arr = np.asarray(values)
    arr = np.ascontiguousarray(arr, dtype="<f8" if arr.dtype.kind == "f" else "<i8")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: VTK data contains non-finite values")
    data = arr.tobytes()
    components = 1 if arr.ndim == 1 else int(np.prod(arr.shape[1:]))
    ncomp = f' NumberOfComponents="{components}"' if components != 1 else ""
    text = base64.b64encode(np.uint64(len(data)).astype("<u8").tobytes() + data).decode("ascii")
    return (f'        <DataArray type="{_VTK_TYPES[arr.dtype]}" Name="{name}"{ncomp} '
            f'format="binary">{text}</DataArray>\n')


def _vtk_block(tag: str, arrays: list[str]) -> str:
    return f"      <{tag}>\n" + "".join(arrays) + f"      </{tag}>\n" if arrays \
        else f"      <{tag}/>\n"


def _polydata(n_points: int, n_polys: int, point_data: list[str], cell_data: list[str],
              points: str, topology: str) -> str:
    return "".join([
        '<?xml version="1.0"?>\n<VTKFile type="PolyData" version="1.0" '
        'byte_order="LittleEndian" header_type="UInt64">\n  <PolyData>\n',
        f'    <Piece NumberOfPoints="{n_points}" NumberOfVerts="0" NumberOfLines="0" '
        f'NumberOfStrips="0" NumberOfPolys="{n_polys}">\n',
        _vtk_block("PointData", point_data), _vtk_block("CellData", cell_data),
        "      <Points>\n", points, "      </Points>\n", "      <Polys>\n", topology,
        "      </Polys>\n    </Piece>\n  </PolyData>\n</VTKFile>\n"])


def _triangle_topology(triangles) -> str:
    triangles = np.asarray(triangles, dtype=np.int64)
    return (_vtk_array("connectivity", triangles.reshape(-1))
            + _vtk_array("offsets", 3 * np.arange(1, triangles.shape[0] + 1, dtype=np.int64)))


def _write_bytes(path: Path, text: str) -> None:
    """Atomic (a temporary renamed into place); no fsync: the CLI stages the whole folder and
    moves it into place at the end."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="ascii")
    os.replace(tmp, path)


class _ShipSeries:
    """The ParaView series of a ship run (module docstring): the rubble as ``ridge build
    --vtk`` writes it (triangles; ``body_id``, ``velocity`` m/s, ``velocity_magnitude`` m/s on
    points and cells) and the hull's surface, indexed by ``<name>.pvd``. What does not change
    between frames (triangles, ``body_id``, the hull's cell data) is encoded once."""

    def __init__(self, directory, name: str, rubble: "_Rubble", hull: "_Hull"):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.name = name
        self.entries: list[tuple[float, str, int]] = []
        self.frame_count = 0
        n = rubble.n
        self.point_owner = np.repeat(np.arange(n), np.diff(rubble.vert_offset))
        self.tri_owner = np.repeat(np.arange(n), np.diff(rubble.tri_offset))
        body_id = np.arange(n, dtype=np.int64)
        self.point_id = _vtk_array("body_id", body_id[self.point_owner])
        self.cell_id = _vtk_array("body_id", body_id[self.tri_owner])
        self.rubble_topology = _triangle_topology(rubble.triangles)
        self.n_tri = int(rubble.triangles.shape[0])
        self.hull_topology = _triangle_topology(hull.triangles)
        self.hull_cells = [_vtk_array(k, v) for k, v in (hull.cell_data or {}).items()]
        self.n_hull = (int(hull.vertices.shape[0]), int(hull.triangles.shape[0]))

    @property
    def pvd_path(self) -> Path:
        return self.directory / f"{self.name}.pvd"

    def write_frame(self, time: float, points, velocity, hull_points) -> None:
        """``points`` (NV, 3) m the rubble's world vertices, ``velocity`` (n, 3) m/s per piece,
        ``hull_points`` the hull's surface at its pose."""
        speed = np.linalg.norm(velocity, axis=1)
        k = self.frame_count
        rubble = self.directory / f"{self.name}_particles_{k:06d}.vtp"
        _write_bytes(rubble, _polydata(
            points.shape[0], self.n_tri,
            [self.point_id, _vtk_array("velocity", velocity[self.point_owner]),
             _vtk_array("velocity_magnitude", speed[self.point_owner])],
            [self.cell_id, _vtk_array("velocity", velocity[self.tri_owner]),
             _vtk_array("velocity_magnitude", speed[self.tri_owner])],
            _vtk_array("Points", points), self.rubble_topology))
        hull = self.directory / f"{self.name}_hull_{k:06d}.vtp"
        _write_bytes(hull, _polydata(*self.n_hull, [], self.hull_cells,
                                     _vtk_array("Points", hull_points), self.hull_topology))
        self.entries += [(float(time), rubble.name, 0), (float(time), hull.name, 1)]
        self.frame_count += 1
        # the index after each frame: an interrupted run leaves a valid collection
        _write_bytes(self.pvd_path, "".join(
            ['<?xml version="1.0"?>\n<VTKFile type="Collection" version="1.0" '
             'byte_order="LittleEndian">\n  <Collection>\n']
            + [f'    <DataSet timestep="{t!r}" group="" part="{part}" file={quoteattr(file)}/>\n'
               for t, file, part in self.entries] + ["  </Collection>\n</VTKFile>\n"]))


class _Rubble:
    """The rubble pieces' geometry (bodies 0..n-1 of the world): triangles for the VTK, polygon
    faces for the views."""

    def __init__(self, geometry, n: int):
        g = geometry
        self.n = n
        self.vert_offset = np.asarray(g.vert_offset[:n + 1], dtype=np.int64)
        self.vertices = np.asarray(g.vertices[:self.vert_offset[-1]], dtype=float)
        self.tri_offset = np.asarray(g.tri_offset[:n + 1], dtype=np.int64)
        self.triangles = np.asarray(g.triangles[:self.tri_offset[-1]], dtype=np.int64)
        face_offset = np.asarray(g.face_offset[:n + 1], dtype=np.int64)
        nf = int(face_offset[-1])
        self.face_offset = face_offset
        self.face_normal = np.asarray(g.face_normal[:nf], dtype=float)
        self.face_owner = np.repeat(np.arange(n), np.diff(face_offset))
        self.loop_offset = np.asarray(g.loop_offset[:nf + 1], dtype=np.int64)
        self.loop_vertex = np.asarray(g.loop_vertex[:self.loop_offset[-1]], dtype=np.int64)

    def world(self, snap: Snapshot, normals: bool = True):
        """The vertices (NV, 3) m in the world frame and, with ``normals``, the face normals."""
        from dem_core.io.vtk import rotate_to_world
        verts = rotate_to_world(self.vertices, self.vert_offset, snap.position, snap.quaternion)
        if not normals:
            return verts
        normals = rotate_to_world(self.face_normal, self.face_offset, np.zeros_like(snap.position),
                                  snap.quaternion)
        return verts, normals

    def faces(self, snap: Snapshot, axis: int, dims: tuple[int, int], order_key,
              padded: bool = False):
        """Projected polygon faces facing the viewer on the negative ``axis`` side, ordered far
        to near by ``order_key`` (per piece, drawn first = largest): (polygons, owners).
        ``padded``: the polygons as one (F, L, 2) array, each repeating its last vertex up to
        the longest one's L (the same shapes; matplotlib makes the paths of such an array
        without checking each)."""
        verts, normals = self.world(snap)
        sel = np.flatnonzero(normals[:, axis] < -1e-9)
        if sel.size == 0:
            return (np.zeros((0, 3, 2)) if padded else []), np.zeros(0, dtype=np.int64)
        owner = self.face_owner[sel]
        order = np.argsort(-order_key[owner], kind="stable")
        sel, owner = sel[order], owner[order]
        starts, ends = self.loop_offset[sel], self.loop_offset[sel + 1]
        lengths = ends - starts
        if padded:
            index = starts[:, None] + np.minimum(np.arange(int(lengths.max()))[None, :],
                                                 lengths[:, None] - 1)
            return verts[self.loop_vertex[index]][..., list(dims)], owner
        index = np.repeat(ends - np.cumsum(lengths), lengths) + np.arange(int(lengths.sum()))
        points = verts[self.loop_vertex[index]][:, list(dims)]
        return np.split(points, np.cumsum(lengths)[:-1]), owner


def _union_outline(polygons, resolution: float):
    """The outline of the union of 2-D polygons as a list of (k, 2) lines, from a grid of
    ``resolution`` m (marching squares on the filled grid)."""
    import contourpy
    polygons = [p for p in polygons if len(p) >= 3]
    allpts = np.vstack(polygons)
    lo, hi = allpts.min(axis=0) - 2 * resolution, allpts.max(axis=0) + 2 * resolution
    xs = np.arange(lo[0], hi[0] + resolution, resolution)
    ys = np.arange(lo[1], hi[1] + resolution, resolution)
    inside = np.zeros((ys.size, xs.size), dtype=bool)
    for poly in polygons:
        # the polygons are convex and counter-clockwise (scipy's ConvexHull): a grid point is
        # inside when it is left of every edge; only the polygon's bounding box is tested
        i0, i1 = np.searchsorted(xs, poly[:, 0].min()), np.searchsorted(xs, poly[:, 0].max(),
                                                                         side="right")
        j0, j1 = np.searchsorted(ys, poly[:, 1].min()), np.searchsorted(ys, poly[:, 1].max(),
                                                                         side="right")
        if i1 <= i0 or j1 <= j0:
            continue
        px, py = np.meshgrid(xs[i0:i1], ys[j0:j1])
        edge = np.roll(poly, -1, axis=0) - poly
        left = (edge[:, 0, None, None] * (py - poly[:, 1, None, None])
                - edge[:, 1, None, None] * (px - poly[:, 0, None, None]))
        scale = np.linalg.norm(edge, axis=1)[:, None, None]
        inside[j0:j1, i0:i1] |= np.all(left >= -1e-9 * scale, axis=0)
    z = inside.astype(float)
    return [line for line in contourpy.contour_generator(xs, ys, z).lines(0.5) if len(line) > 1]


def _convex_outline(points2d) -> np.ndarray:
    from scipy.spatial import ConvexHull, QhullError
    try:
        hull = ConvexHull(points2d)
    except QhullError:      # a part seen edge-on: no area
        return points2d[:0]
    return points2d[hull.vertices]


class _Hull:
    """The hull's surface for the VTK (mesh, or the convex parts) and its convex parts for the
    views, in the ship body frame (origin at the CG)."""

    def __init__(self, hull):
        self.parts = [np.asarray(p.vertices, dtype=float) for p in hull.parts]
        if hull.mesh is not None:
            self.vertices = np.asarray(hull.mesh.vertices, dtype=float)
            self.triangles = np.asarray(hull.mesh.triangles, dtype=np.int64)
            self.cell_data = None
        else:
            self.vertices, self.triangles, owner = hull.concatenated()
            self.cell_data = {"part": owner.astype(np.int64)}
        # outlines of the union of the parts in the body frame, seen from below (x, y) and from
        # the side (x, z), once: drawn moved with the hull's pose
        res = max(2e-3, 1e-3 * float(np.ptp(np.vstack(self.parts)[:, 0])))
        self.outline_xy = _union_outline([_convex_outline(p[:, [0, 1]]) for p in self.parts], res)
        self.outline_xz = _union_outline([_convex_outline(p[:, [0, 2]]) for p in self.parts], res)

    def surface(self, snap: Snapshot):
        return _rotate(self.vertices, snap.hull_quaternion, snap.hull_position)

    def part_polygons(self, snap: Snapshot, dims):
        return [_convex_outline(_rotate(p, snap.hull_quaternion, snap.hull_position)[:, list(dims)])
                for p in self.parts]

    def outlines(self, snap: Snapshot, dims):
        """The body-frame outline moved to the pose: the (dims) block of the rotation applied
        (exact for pitch alone in the side view; in the bottom view a pitch shortens x by
        cos(pitch) and the z offset of the outline's points is left out)."""
        rot = _rotation(snap.hull_quaternion)
        block = rot[np.ix_(dims, dims)]
        shift = np.asarray(snap.hull_position)[list(dims)]
        lines = self.outline_xy if dims == (0, 1) else self.outline_xz
        return [line @ block.T + shift for line in lines]

    def extent(self, snap: Snapshot) -> np.ndarray:
        pts = np.vstack([_rotate(p, snap.hull_quaternion, snap.hull_position)
                         for p in self.parts])
        return np.concatenate([pts.min(axis=0), pts.max(axis=0)])


class ShipRecorder:
    """Collects the frames and views of one ship run (module docstring). The run calls
    :meth:`observe` at step 0 and after every step with the step count, the time, the ship's
    surge speed, whether the step is an output row (a CSV row: the minimum speed and the
    asked times are looked for among them), whether it is the last one, and a function
    returning the DEM world's state ({"position", "quaternion", "velocity", "struct_position",
    "struct_quaternion"}, world arrays of all bodies), called only when a frame or a view needs
    it; :meth:`write` draws the views and the animation at the end."""

    def __init__(self, options: ViewOptions, scene, hull, world, n_rubble: int, structure: int,
                 every: int):
        wall = _time.perf_counter()
        self.options = options
        self.scene = scene
        self.every = int(every)
        self.structure = int(structure)
        self.world = world
        self.rubble = _Rubble(world.geometry, n_rubble)
        self.hull = _Hull(hull)
        self.series = None
        if options.vtk_dir is not None:
            self.series = _ShipSeries(options.vtk_dir, f"{scene.name}_ship", self.rubble,
                                      self.hull)
        self.frames: list[Snapshot] = []        # animation frames
        self.frame_times: list[float] = []
        self.min_snapshot: Snapshot | None = None
        self.end_snapshot: Snapshot | None = None
        self.time_snapshots: dict[float, Snapshot] = {}
        self._pending = list(options.view_times) if options.views_dir is not None else []
        self.steps = 0
        self.vtk_wall = 0.0        # s: of it, writing the VTK frames
        self.render_wall = _time.perf_counter() - wall    # s: all the recorder's work

    # -- during the run ----------------------------------------------------------------------
    def _snapshot(self, t, vx, state) -> Snapshot:
        n, s = self.rubble.n, self.structure
        return Snapshot(float(t), float(vx),
                        np.array(state["position"][:n], dtype=float),
                        np.array(state["quaternion"][:n], dtype=float),
                        np.array(state["velocity"][:n], dtype=float),
                        np.array(state["struct_position"][s], dtype=float),
                        np.array(state["struct_quaternion"][s], dtype=float))

    def observe(self, k: int, t: float, vx: float, row: bool, last: bool, state_fn) -> None:
        self.steps = k
        frame = k % self.every == 0 or last
        if not (frame or (row and self.options.rows_wanted)):
            return          # most DEM steps: nothing to do
        wall = _time.perf_counter()
        cache = {}

        def snap():
            if "s" not in cache:
                cache["s"] = self._snapshot(t, vx, state_fn())
            return cache["s"]
        if frame:
            self._frame(snap())
        if row and self.options.rows_wanted:
            if self.min_snapshot is None or vx < self.min_snapshot.vx:
                self.min_snapshot = snap()
        if row and self.options.views_dir is not None:
            while self._pending and t >= self._pending[0] - 1e-9:
                self.time_snapshots[self._pending.pop(0)] = snap()
            if last:
                self.end_snapshot = snap()
        self.render_wall += _time.perf_counter() - wall

    def _frame(self, snap: Snapshot) -> None:
        self.frame_times.append(snap.time)
        if self.series is not None:
            wall = _time.perf_counter()
            self.series.write_frame(snap.time, self.rubble.world(snap, normals=False),
                                    snap.velocity, self.hull.surface(snap))
            self.vtk_wall += _time.perf_counter() - wall
        if self.options.animation is not None:
            self.frames.append(snap)

    # -- after the run -----------------------------------------------------------------------
    def _views(self) -> list[tuple[str, str, Snapshot]]:
        if self.options.views_dir is None:
            return []
        views = [(f"t_{t:.3f}.png", f"t = {t:g} s asked", s)
                 for t, s in sorted(self.time_snapshots.items())]
        if self.min_snapshot is not None:
            views.append(("min_speed.png", "minimum ship speed", self.min_snapshot))
        if self.end_snapshot is not None:
            views.append(("end.png", "end of run", self.end_snapshot))
        return views

    def _scales(self, snaps):
        """Common axis limits (xmin, xmax, ymin, ymax, zmin, zmax) and colour limits."""
        r = self.rubble
        radius = float(np.max(np.linalg.norm(r.vertices, axis=1))) if r.vertices.size else 0.0
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        values = []
        for s in snaps:
            ext = self.hull.extent(s)
            lo = np.minimum(lo, np.minimum(ext[:3], s.position.min(axis=0) - radius))
            hi = np.maximum(hi, np.maximum(ext[3:], s.position.max(axis=0) + radius))
            values.append(self._values(s))
        margin = 0.05
        limits = np.ravel(np.column_stack([lo - margin, hi + margin]))
        values = np.concatenate(values)
        if self.options.color == "depth":
            clim = (min(0.0, float(values.min())), max(float(values.max()), 1e-3))
        else:
            clim = (0.0, max(float(np.percentile(values, 99)), 1e-3))
        return limits, clim

    def _values(self, s: Snapshot) -> np.ndarray:
        if self.options.color == "depth":
            return -s.position[:, 2]
        return np.linalg.norm(s.velocity, axis=1)

    @property
    def color_label(self) -> str:
        return ("piece depth below waterline [m]" if self.options.color == "depth"
                else "piece speed [m/s]")

    def write(self) -> dict:
        """Draw the views and the animation (when asked for); returns what was written."""
        wall = _time.perf_counter()
        out = {"frames": len(self.frame_times), "steps_between_frames": self.every}
        bottom = self.min_snapshot if self.options.min_speed_bottom is not None else None
        snaps = [s for _, _, s in self._views()] + self.frames
        if bottom is not None:
            snaps.append(bottom)
        if not snaps:
            return out
        limits, clim = self._scales(snaps)
        import matplotlib
        matplotlib.use("Agg")
        start = _time.perf_counter()
        if self.options.views_dir is not None:
            folder = Path(self.options.views_dir)
            folder.mkdir(parents=True, exist_ok=True)
            index = []
            for name, what, snap in self._views():
                self._draw_views(folder / name, snap, what, limits, clim)
                index.append(dict(file=name, moment=what, time=snap.time, vx=snap.vx))
            from dem_core.io.atomic import atomic_path
            with atomic_path(folder / "views.json") as tmp:
                tmp.write_text(json.dumps(dict(scene=self.scene.name, color=self.options.color,
                                               views=index), indent=1) + "\n", encoding="utf-8")
            out["views"] = index
            out["views_missing"] = [t for t in self._pending]
        if bottom is not None:
            path = Path(self.options.min_speed_bottom)
            self._draw_bottom(path, bottom, "minimum ship speed", limits, clim)
            out["min_speed_bottom"] = dict(file=str(path), time=bottom.time, vx=bottom.vx)
        out["views_s"] = _time.perf_counter() - start
        if self.options.animation is not None:
            start = _time.perf_counter()
            self._write_animation(Path(self.options.animation), limits, clim)
            out["animation_frames"] = len(self.frames)
            out["animation_s"] = _time.perf_counter() - start
        self.render_wall += _time.perf_counter() - wall
        out["vtk_s"] = self.vtk_wall
        out["wall_s"] = self.render_wall
        return out

    # -- drawing -----------------------------------------------------------------------------
    def _cmap(self):
        import matplotlib
        return matplotlib.colormaps["viridis" if self.options.color == "depth" else "plasma"]

    def _draw_panel(self, ax, snap, view, limits, norm) -> list:
        """Draw one view of ``snap`` into ``ax``; returns the artists that depend on the
        moment (an animation removes them for the next frame)."""
        from matplotlib.collections import PolyCollection
        cmap = self._cmap()
        values = self._values(snap)
        fill = dict(facecolor="0.82", edgecolor="0.82", linewidths=0.6)   # no seams
        if view == "bottom":
            hull_polys, polys, owner = self._bottom_data(snap)
            artists = [ax.add_collection(PolyCollection(hull_polys, zorder=1, **fill))]
            layers = [(polys, owner, 2)]
            dims = (0, 1)
        else:
            hull_polys = [p for p in self.hull.part_polygons(snap, (0, 2)) if len(p) >= 3]
            # seen from -y: far pieces (y beyond the hull's centre line) behind the hull
            polys, owner = self.rubble.faces(snap, 1, (0, 2), snap.position[:, 1])
            far = snap.position[owner, 1] > snap.hull_position[1]
            layers = [([p for p, f in zip(polys, far) if f], owner[far], 1),
                      ([p for p, f in zip(polys, far) if not f], owner[~far], 3)]
            artists = [ax.add_collection(PolyCollection(hull_polys, zorder=2, **fill))]
            if not ax.lines:
                ax.axhline(0.0, color="tab:blue", lw=0.8, ls="--", zorder=0.5)
                ax.text(limits[0] + 0.02, 0.01, "waterline", color="tab:blue", fontsize=7,
                        va="bottom")
            dims = (0, 2)
        for layer, who, z in layers:
            if not len(layer):
                continue
            coll = PolyCollection(layer, cmap=cmap, norm=norm, edgecolor="0.15",
                                  linewidths=0.15, zorder=z)
            coll.set_array(values[who])
            artists.append(ax.add_collection(coll))
        for line in self.hull.outlines(snap, dims):
            artists.extend(ax.plot(line[:, 0], line[:, 1], color="k", lw=1.0, zorder=4))
        ax.set_xlim(limits[0], limits[1])
        if view == "bottom":
            ax.set_ylim(limits[3], limits[2])       # seen from below: +y points down
            ax.set_ylabel("y [m]")
            ax.set_title("bottom view (seen from below)", fontsize=9)
        else:
            ax.set_ylim(limits[4], limits[5])
            ax.set_ylabel("z [m]")
            ax.set_title("side view (seen from -y)", fontsize=9)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.grid(True, alpha=0.25, lw=0.5)
        return artists

    def _bottom_data(self, snap, padded: bool = False):
        """What the bottom view of ``snap`` draws: the hull parts' polygons, the rubble's faces
        seen from below (ordered top to bottom: the lowest drawn last, all in front of the hull,
        which they are under or beside; ``padded``: as :meth:`_Rubble.faces`) and the pieces
        they belong to."""
        hull_polys = [p for p in self.hull.part_polygons(snap, (0, 1)) if len(p) >= 3]
        polys, owner = self.rubble.faces(snap, 2, (0, 1), snap.position[:, 2], padded)
        return hull_polys, polys, owner

    def _figure(self, panels, limits):
        import matplotlib.pyplot as plt
        xr = limits[1] - limits[0]
        spans = {"side": limits[5] - limits[4], "bottom": limits[3] - limits[2]}
        width = 9.0  # in, data width of the panels
        heights = [max(width * spans[p] / xr, 0.6) for p in panels]
        fig = plt.figure(figsize=(width + 1.8, max(sum(heights) + 0.75 * len(panels) + 0.45,
                                                   3.2)), layout="constrained")
        axes = fig.subplots(len(panels), 1, gridspec_kw=dict(height_ratios=heights),
                            squeeze=False)[:, 0]
        return fig, axes

    def _title(self, snap, what) -> str:
        speed = f", ship speed {snap.vx:.3f} m/s" if math.isfinite(snap.vx) else ""
        return f"{self.scene.name}: {what}, t = {snap.time:.3f} s{speed}"

    def _draw_views(self, path, snap, what, limits, clim) -> None:
        import matplotlib.pyplot as plt
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        from dem_core.io.atomic import atomic_path
        norm = Normalize(*clim)
        fig, axes = self._figure(("side", "bottom"), limits)
        self._draw_panel(axes[0], snap, "side", limits, norm)
        self._draw_panel(axes[1], snap, "bottom", limits, norm)
        fig.colorbar(ScalarMappable(norm, self._cmap()), ax=list(axes), label=self.color_label,
                     shrink=0.9, extend="max" if self.options.color == "speed" else "neither")
        fig.suptitle(self._title(snap, what), fontsize=11)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=120)
        plt.close(fig)

    def _draw_bottom(self, path, snap, what, limits, clim) -> None:
        """The bottom view alone of ``snap`` (``min_speed_bottom``), as in ``_draw_views``."""
        import matplotlib.pyplot as plt
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        from dem_core.io.atomic import atomic_path
        norm = Normalize(*clim)
        fig, axes = self._figure(("bottom",), limits)
        self._draw_panel(axes[0], snap, "bottom", limits, norm)
        fig.colorbar(ScalarMappable(norm, self._cmap()), ax=axes[0], label=self.color_label,
                     shrink=0.9, extend="max" if self.options.color == "speed" else "neither")
        fig.suptitle(self._title(snap, what), fontsize=11)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=120)
        plt.close(fig)

    def _bottom_frames(self, limits, norm) -> list[np.ndarray]:
        """The bottom view of every animation frame in one figure: the axes, ticks, colour bar
        and title laid out and drawn once, the moment's artists (hull fill, rubble faces, hull
        outline, the time and speed right above the axes) made once and moved to each frame's
        data (set_verts, set_array, set_data, set_text), drawn onto a copy of that
        background."""
        import matplotlib.pyplot as plt
        from matplotlib.cm import ScalarMappable
        fig, axes = self._figure(("bottom",), limits)
        fig.set_dpi(ANIMATION_DPI)
        ax = axes[0]
        fig.colorbar(ScalarMappable(norm, self._cmap()), ax=ax, label=self.color_label,
                     shrink=0.9, extend="max" if self.options.color == "speed" else "neither")
        fig.suptitle(f"{self.scene.name}: bottom view", fontsize=11)
        artists = self._draw_panel(ax, self.frames[0], "bottom", limits, norm)
        # _draw_panel's artists: the hull fill, the rubble's faces (none when no face is seen
        # from below), the outline's lines
        cut = len(artists) - len(self.hull.outline_xy)
        hull_fill, rubble, lines = artists[0], artists[1:cut], artists[cut:]
        rubble = rubble[0] if rubble else None
        if rubble is None:
            from matplotlib.collections import PolyCollection
            rubble = ax.add_collection(PolyCollection([], cmap=self._cmap(), norm=norm,
                                                      edgecolor="0.15", linewidths=0.15,
                                                      zorder=2))
            artists.append(rubble)
        # the moment's text is short (a new string is laid out and rendered glyph by glyph)
        moment = ax.text(1.0, 1.02, self._moment(self.frames[0]), transform=ax.transAxes,
                         ha="right", va="bottom", fontsize=9)
        artists.append(moment)
        fig.canvas.draw()                       # the layout, with a frame in place
        fig.set_layout_engine("none")
        for artist in artists:
            artist.set_visible(False)
        fig.canvas.draw()
        background = fig.canvas.copy_from_bbox(fig.bbox)
        for artist in artists:
            artist.set_visible(True)
        order = sorted(artists, key=lambda a: a.get_zorder())
        images = []
        for snap in self.frames:
            fig.canvas.restore_region(background)
            hull_polys, polys, owner = self._bottom_data(snap, padded=True)
            hull_fill.set_verts(hull_polys)
            rubble.set_verts(polys)
            rubble.set_array(self._values(snap)[owner])
            for line, xy in zip(lines, self.hull.outlines(snap, (0, 1))):
                line.set_data(xy[:, 0], xy[:, 1])
            moment.set_text(self._moment(snap))
            for artist in order:
                ax.draw_artist(artist)
            images.append(np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy())
        plt.close(fig)
        return images

    @staticmethod
    def _moment(snap) -> str:
        speed = f", ship speed {snap.vx:.3f} m/s" if math.isfinite(snap.vx) else ""
        return f"t = {snap.time:.3f} s{speed}"

    def _write_animation(self, path: Path, limits, clim) -> None:
        from matplotlib.colors import Normalize

        from dem_core.io.atomic import atomic_path
        norm = Normalize(*clim)
        images = self._bottom_frames(limits, norm)
        # one size for all (a layout engine may differ by a pixel), even for the video codec
        h = max(i.shape[0] for i in images)
        w = max(i.shape[1] for i in images)
        h, w = h + (-h) % 16, w + (-w) % 16
        frames = []
        for image in images:
            padded = np.full((h, w, 3), 255, dtype=np.uint8)
            padded[:image.shape[0], :image.shape[1]] = image
            frames.append(padded)
        suffix = path.suffix.lower()
        with atomic_path(path) as tmp:
            if suffix == ".gif":
                _write_gif(tmp, frames, 1000.0 / self.options.fps)
            else:
                import imageio.v2 as imageio
                writer = imageio.get_writer(str(tmp), format="FFMPEG", mode="I",
                                            fps=self.options.fps, codec="libx264",
                                            macro_block_size=16, pixelformat="yuv420p")
                try:
                    for frame in frames:
                        writer.append_data(frame)
                finally:
                    writer.close()


def _write_gif(path, frames: list[np.ndarray], duration_ms: float) -> None:
    """An animated GIF of RGB ``frames`` with one palette for all (255 colours, median cut of
    every other pixel of the first, middle and last frames side by side) and no dithering: a palette per frame
    (imageio's way) costs ten times as much, and the views are flat colours."""
    from PIL import Image
    # every other pixel of each: the palette of flat colours is the same, at a quarter the cost
    sample = np.concatenate([frames[0], frames[len(frames) // 2], frames[-1]], axis=1)[::2, ::2]
    palette = Image.fromarray(sample).quantize(colors=255, method=Image.Quantize.MEDIANCUT,
                                               dither=Image.Dither.NONE)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE)
              for f in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:],
                   duration=duration_ms, loop=0)
