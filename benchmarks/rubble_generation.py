"""Rubble generation throughput: prints pieces per second for dem_core.generate_rubble.

    python benchmarks/rubble_generation.py [--n 100000] [--repeat 5]

The first call compiles (or loads cached) numba kernels and is reported separately.
"""
from __future__ import annotations

import argparse
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000, help="pieces per call (default 100000)")
    parser.add_argument("--repeat", type=int, default=5, help="timed calls (default 5)")
    args = parser.parse_args()

    start = time.perf_counter()
    import dem_core
    dem_core.generate_rubble(10, 0.02, seed=0)
    print(f"import + first call (numba compile or cache load): {time.perf_counter() - start:.2f} s")

    for shape in ("polygon", "box"):
        times = []
        for seed in range(args.repeat):
            start = time.perf_counter()
            rubble = dem_core.generate_rubble(args.n, 0.02, shape=shape, seed=seed)
            times.append(time.perf_counter() - start)
        best, median = min(times), sorted(times)[len(times) // 2]
        print(f"{shape:8s} n={args.n}: best {best * 1e3:.0f} ms, median {median * 1e3:.0f} ms "
              f"({args.n / best / 1e6:.2f} M pieces/s), {len(rubble.flat_faces)} triangles")


if __name__ == "__main__":
    main()
