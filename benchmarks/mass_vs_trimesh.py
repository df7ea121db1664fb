"""How closely dem_core.mass_properties agrees with trimesh on generated rubble (README figure).

    python benchmarks/mass_vs_trimesh.py [--n 500] [--thickness 0.02] [--seed 1]

Per piece: relative volume and area difference, centroid difference over the piece size,
inertia-tensor difference over its largest entry; prints the largest of each over the pieces
(the tests bound them at 1e-9, SPEC §2).
"""
from __future__ import annotations

import argparse

import numpy as np
import trimesh

from dem_core import generate_rubble, mass_properties


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=500)
    parser.add_argument("--thickness", type=float, default=0.02)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    worst = dict(volume=0.0, area=0.0, centroid=0.0, inertia=0.0)
    for piece in generate_rubble(args.n, args.thickness, seed=args.seed).pieces:
        v = np.asarray(piece.vertices, dtype=float)
        faces = np.asarray(piece.faces)   # the generator's outward triangles
        props = mass_properties(v, faces)
        mesh = trimesh.Trimesh(vertices=v, faces=faces, process=False)
        assert mesh.is_watertight and mesh.is_winding_consistent
        size = np.ptp(v, axis=0).max()
        worst["volume"] = max(worst["volume"], abs(props.volume / mesh.volume - 1))
        worst["area"] = max(worst["area"], abs(props.area / mesh.area - 1))
        worst["centroid"] = max(worst["centroid"],
                                np.abs(props.centroid - mesh.center_mass).max() / size)
        worst["inertia"] = max(worst["inertia"], np.abs(props.inertia - mesh.moment_inertia).max()
                               / np.abs(mesh.moment_inertia).max())
    print(f"{args.n} pieces of {args.thickness} m: largest relative differences to trimesh: "
          + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))


if __name__ == "__main__":
    main()
