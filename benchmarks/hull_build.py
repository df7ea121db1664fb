"""Convex-body packing time against vertex count (issue 33: the hull build was O(faces^2)).

    python benchmarks/hull_build.py [--sizes 1000 3000 10000] [--repeat 3]

Prints the best wall time of ``dem_core.pack_polyhedra`` for points on a sphere (every point a
vertex, 2n - 4 triangles) and the scaling exponent between successive sizes: about 1 to 1.3 for
the k-d tree and blocked checks, 2 for the former all-pairs comparison. The test suite checks
the result (vertex and face counts, volume, memory peak), not the time."""
from __future__ import annotations

import argparse
import math
import time

import numpy as np


def fibonacci_sphere(n: int, radius: float = 0.5) -> np.ndarray:
    i = np.arange(n) + 0.5
    polar, azimuth = np.arccos(1 - 2 * i / n), np.pi * (1 + 5 ** 0.5) * i
    return radius * np.c_[np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar),
                          np.cos(polar)]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 3000, 10000])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    from dem_core import pack_polyhedra
    pack_polyhedra([fibonacci_sphere(100)])  # numba compile outside the timing
    previous = None
    print(f"{'vertices':>9} {'faces':>7} {'best s':>8} {'exponent':>9}")
    for n in args.sizes:
        best = math.inf
        for _ in range(args.repeat):
            start = time.perf_counter()
            geom = pack_polyhedra([fibonacci_sphere(n)])
            best = min(best, time.perf_counter() - start)
        exponent = ("" if previous is None else
                    f"{math.log(best / previous[1]) / math.log(n / previous[0]):9.2f}")
        print(f"{n:9d} {int(geom.face_offset[-1]):7d} {best:8.3f} {exponent:>9}")
        previous = (n, best)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
