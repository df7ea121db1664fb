"""Maps of where the ridge pushes on the hull (issue 31 part 3): the time-averaged contact
pressure and the fraction of time each patch of the hull's surface is covered by rubble.

:class:`HullMaps` reads the touching rubble-hull pairs the DEM resolved at a step
(:meth:`dem_core.engine.simulation.Simulation.structure_contacts`: each contact's point, outward
normal, the contact law's overlap area A and force), in the ship body frame, and spreads each
contact over the patches (triangles of the hull's surface: the mesh of a mesh hull, else its
convex parts' faces, subdivided to edges of at most ``max_edge``, default 1/60 of the hull's
length) whose centroid lies within sqrt(A/pi) + max_edge/2 of the contact point and whose
normal is within 60 deg of the contact's (the nearest patch when none): its normal force
max(0, -f.n) N is shared in proportion to the patches' areas, and those patches count as covered
at that sample. The ridge element (:mod:`fmu_ridge.ridge_element`, parameters ``maps``,
``maps_every``, ``maps_file``) calls :meth:`observe` at its initial state and after every
``maps_every`` DEM steps (default: every 0.01 s of simulated time; a sample of the contacts,
not a second computation of them), in the monolithic run and inside the ridge FMU alike, so
"time-averaged" is the mean over those samples:

* ``mean_pressure`` Pa = (sum over samples of the patch's share of normal force) / (samples x
  patch area);
* ``covered_fraction`` (-) = samples in which the patch was covered / samples.

:meth:`save` writes the patches and the sums as an npz (the ridge FMU's ``maps_file``),
:meth:`load` reads it back; :meth:`write` gives ``<scene>_hull_maps.vtp`` (the surface in the body frame, m, with those two
and ``mean_normal_force`` N as VTK cell data) and ``<scene>_hull_maps.png`` (bottom, seen from
below, and the starboard side, seen from -y; pressure left, covered fraction right).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["HullMaps"]

_COS_NORMAL = math.cos(math.radians(60.0))


def _rotation(q) -> np.ndarray:
    """The rotation matrix of the unit quaternion (w, x, y, z), body to world."""
    w, x, y, z = (float(v) for v in q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class HullMaps:
    """Accumulates the maps of one run (module docstring)."""

    def __init__(self, hull, max_edge: float | None = None):
        import trimesh.remesh
        if hull.mesh is not None:
            vertices = np.asarray(hull.mesh.vertices, dtype=float)
            triangles = np.asarray(hull.mesh.triangles, dtype=np.int64)
        else:
            vertices, triangles, _ = hull.concatenated()
        length = float(np.ptp(vertices[:, 0]))
        max_edge = float(max_edge) if max_edge else length / 60.0
        vertices, triangles = trimesh.remesh.subdivide_to_size(vertices, triangles,
                                                               max_edge, max_iter=12)
        self._patches(vertices, triangles, max_edge)

    def _patches(self, vertices, triangles, max_edge: float) -> None:
        from scipy.spatial import cKDTree
        self.max_edge = float(max_edge)
        self.vertices = np.asarray(vertices, dtype=float)
        self.triangles = np.asarray(triangles, dtype=np.int64)
        tri = self.vertices[self.triangles]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        twice = np.linalg.norm(cross, axis=1)
        self.area = 0.5 * twice                                     # m^2
        self.normal = cross / np.maximum(twice, 1e-300)[:, None]     # outward (the parts are)
        self.centroid = tri.mean(axis=1)
        self._tree = cKDTree(self.centroid)
        self.reset()

    def reset(self) -> None:
        """No sample yet."""
        n = self.triangles.shape[0]
        self.force_sum = np.zeros(n)      # N, summed over samples
        self.covered_count = np.zeros(n, dtype=np.int64)
        self.samples = 0
        self._undo = None

    def checkpoint(self) -> None:
        """Keep what the next samples change (the touched patches' old sums, a few dozen
        numbers each) until :meth:`commit`, so that :meth:`rollback` can put it back exactly:
        the ridge element's refused step, without copying all the sums at every step."""
        self._undo = (self.samples, [])

    def commit(self) -> None:
        self._undo = None

    def rollback(self) -> None:
        """Back to the sums at :meth:`checkpoint` (nothing without one)."""
        if self._undo is None:
            return
        samples, changes = self._undo
        for touched, force, covered in reversed(changes):
            self.force_sum[touched] = force
            self.covered_count[touched] = covered
        self.samples = samples
        self._undo = None

    def state(self) -> dict:
        """The sums (copies): force_sum N, covered_count, samples."""
        return {"force_sum": self.force_sum.copy(), "covered_count": self.covered_count.copy(),
                "samples": np.int64(self.samples)}

    def set_state(self, state: dict) -> None:
        """Back to the sums of :meth:`state` (ValueError when they are of other patches)."""
        force, covered = np.asarray(state["force_sum"]), np.asarray(state["covered_count"])
        if force.shape != self.force_sum.shape or covered.shape != self.covered_count.shape:
            raise ValueError(f"hull maps state of {force.shape[0]} patches, these maps have "
                             f"{self.force_sum.shape[0]}")
        self.force_sum = np.array(force, dtype=float)
        self.covered_count = np.array(covered, dtype=np.int64)
        self.samples = int(state["samples"])
        self._undo = None

    def save(self, path) -> Path:
        """The patches (vertices m, triangles, max_edge m) and the sums as an npz at ``path``,
        replaced in one rename (a reader never sees half a file)."""
        import os
        path = Path(path)
        tmp = path.with_name(f".{path.name}.tmp.npz")
        np.savez(tmp, vertices=self.vertices, triangles=self.triangles,
                 max_edge=np.float64(self.max_edge), **self.state())
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path) -> "HullMaps":
        """The maps saved by :meth:`save` (the ridge FMU's ``maps_file``)."""
        with np.load(path, allow_pickle=False) as data:
            maps = cls.__new__(cls)
            maps._patches(data["vertices"], data["triangles"], float(data["max_edge"]))
            maps.set_state({k: data[k] for k in ("force_sum", "covered_count", "samples")})
        return maps

    def observe(self, sim, structure: int) -> None:
        """One sample: the contacts of the last DEM step of ``sim`` on structure
        ``structure`` (the hull)."""
        self.samples += 1
        c = sim.structure_contacts()
        if c["area"].size == 0:
            return
        w = sim.world
        rot = _rotation(w.struct_quaternion[structure])
        points = (c["point"] - w.struct_position[structure]) @ rot   # R^T (p - x), rows
        normals = c["normal"] @ rot
        normal_force = np.maximum(0.0, -np.einsum("ij,ij->i", c["force"], c["normal"]))
        radius = np.sqrt(c["area"] / math.pi) + 0.5 * self.max_edge
        n = points.shape[0]
        near = self._tree.query_ball_point(points, radius)
        counts = np.fromiter((len(v) for v in near), dtype=np.int64, count=n)
        idx = (np.fromiter((i for v in near for i in v), dtype=np.int64, count=int(counts.sum()))
               if counts.sum() else np.zeros(0, dtype=np.int64))
        owner = np.repeat(np.arange(n), counts)
        facing = np.einsum("ij,ij->i", self.normal[idx], normals[owner]) >= _COS_NORMAL
        idx, owner = idx[facing], owner[facing]
        placed = np.zeros(n, dtype=bool)
        placed[owner] = True
        lonely = np.flatnonzero(~placed)       # no patch near and facing: the nearest
        if lonely.size:
            idx = np.concatenate([idx, self._tree.query(points[lonely])[1].astype(np.int64)])
            owner = np.concatenate([owner, lonely])
        share = self.area[idx]
        total = np.bincount(owner, weights=share, minlength=n)
        # only the touched patches (a few dozen of thousands): the same sums, bit for bit, as
        # adding a full-length bincount
        touched, which = np.unique(idx, return_inverse=True)
        if self._undo is not None:
            self._undo[1].append((touched, self.force_sum[touched], self.covered_count[touched]))
        self.force_sum[touched] += np.bincount(which, weights=normal_force[owner] * share
                                               / total[owner], minlength=touched.size)
        self.covered_count[touched] += 1

    def fields(self) -> dict:
        """The maps as cell arrays: mean_pressure Pa, covered_fraction -, mean_normal_force N."""
        k = max(self.samples, 1)
        mean_force = self.force_sum / k
        return {"mean_pressure": mean_force / np.maximum(self.area, 1e-300),
                "covered_fraction": self.covered_count / k,
                "mean_normal_force": mean_force}

    def write(self, out_dir, name: str) -> dict:
        """Write the VTK and the PNG into ``out_dir`` (created); returns what was written."""
        from dem_core.io.vtk import write_surface
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        fields = self.fields()
        vtp = write_surface(out / f"{name}_hull_maps.vtp", self.vertices, self.triangles,
                            cell_data=fields)
        png = self._plot(out / f"{name}_hull_maps.png", fields, name)
        return {"vtk": str(vtp), "png": str(png), "samples": self.samples,
                "patches": int(self.area.size),
                "max_mean_pressure": float(fields["mean_pressure"].max(initial=0.0)),
                "covered_area_mean": float(np.sum(fields["covered_fraction"] * self.area))}

    def _plot(self, path: Path, fields: dict, name: str) -> Path:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.collections import PolyCollection

        from dem_core.io.atomic import atomic_path
        tri = self.vertices[self.triangles]
        views = (("bottom (seen from below)", self.normal[:, 2] < -0.3, (0, 1)),
                 ("starboard side (seen from -y)", self.normal[:, 1] < -0.3, (0, 2)))
        maps = (("mean_pressure", "time-averaged contact pressure [Pa]", "viridis"),
                ("covered_fraction", "fraction of time covered [-]", "magma"))
        fig, axes = plt.subplots(2, 2, figsize=(13, 6.5), squeeze=False)
        for r, (view, keep, dims) in enumerate(views):
            polys = tri[keep][:, :, list(dims)]
            if dims == (0, 1):
                polys = polys * np.array([1.0, -1.0])    # seen from below: +y points down
            for col, (key, label, cmap) in enumerate(maps):
                ax = axes[r, col]
                values = fields[key][keep]
                top = float(values.max(initial=0.0))
                coll = PolyCollection(polys, array=values, cmap=cmap, edgecolors="face",
                                      linewidths=0.0, antialiased=False,
                                      clim=(0.0, top if top > 0 else 1.0))
                ax.add_collection(coll)
                ax.autoscale_view()
                ax.set_aspect("equal")
                ax.set_xlabel("x (body frame, forward) [m]")
                ax.set_ylabel("-y [m]" if dims == (0, 1) else "z [m]")
                ax.set_title(f"{view}: {label}", fontsize=9)
                fig.colorbar(coll, ax=ax, shrink=0.8)
        fig.suptitle(f"{name}: where the ridge pushes ({self.samples} samples)")
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=100)
        plt.close(fig)
        return path
