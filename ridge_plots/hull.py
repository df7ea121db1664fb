"""The hull decomposition figure (``ridge hull``'s parts.png, written by
:func:`models.hull_mesh.write_hull_outputs`). Moved from models.hull_mesh."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ridge_plots import save_figure

__all__ = ["plot_parts"]


def plot_parts(hull, path, *, title: str = "") -> Path:
    """PNG: side (x-z), bottom (x-y) and a 3-D view of the convex parts of a
    :class:`models.hull.Hull`, each in its colour, the
    mesh's silhouette edges in black (body frame, metres)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    path = Path(path)
    colours = plt.get_cmap("tab10")
    fig = plt.figure(figsize=(12, 7.5))
    side = fig.add_subplot(2, 2, 1)
    bottom = fig.add_subplot(2, 2, 3)
    view = fig.add_subplot(1, 2, 2, projection="3d")
    for i, part in enumerate(hull.parts):
        colour = colours(i % 10)
        tri = part.vertices[part.triangles]
        for ax, (a, b) in ((side, (0, 2)), (bottom, (0, 1))):
            from scipy.spatial import ConvexHull
            pts = part.vertices[:, [a, b]]
            try:
                outline = pts[ConvexHull(pts).vertices]
            except Exception:   # a part flat in this view
                continue
            ax.fill(outline[:, 0], outline[:, 1], color=colour, alpha=0.45, lw=0.8,
                    edgecolor=colour)
        view.add_collection3d(Poly3DCollection(tri, facecolor=colour, edgecolor="k",
                                               linewidths=0.1, alpha=0.9))
    if hull.mesh is not None:      # the mesh's feature edges (faces meeting at > 20 deg)
        import trimesh
        m = trimesh.Trimesh(hull.mesh.vertices, hull.mesh.triangles, process=False)
        edges = m.face_adjacency_edges[m.face_adjacency_angles > np.radians(20.0)]
        seg = m.vertices[edges]
        for ax, (a, b) in ((side, (0, 2)), (bottom, (0, 1))):
            from matplotlib.collections import LineCollection
            ax.add_collection(LineCollection(seg[:, :, [a, b]], colors="k", linewidths=0.5,
                                             alpha=0.7))
    lo = np.min([p.vertices.min(axis=0) for p in hull.parts], axis=0)
    hi = np.max([p.vertices.max(axis=0) for p in hull.parts], axis=0)
    for ax, (a, b), name in ((side, (0, 2), "side (x-z)"), (bottom, (0, 1), "bottom (x-y)")):
        ax.set_aspect("equal")
        ax.set_xlabel("x [m] (to the bow)")
        ax.set_ylabel("z [m]" if b == 2 else "y [m] (to port)")
        ax.set_title(name)
        ax.grid(True, alpha=0.3)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2
    view.set_xlim(centre[0] - half, centre[0] + half)
    view.set_ylim(centre[1] - half, centre[1] + half)
    view.set_zlim(centre[2] - half, centre[2] + half)
    view.set_xlabel("x [m]")
    view.set_ylabel("y [m]")
    view.set_zlabel("z [m]")
    view.set_title(f"{len(hull.parts)} convex parts")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path, dpi=100)
