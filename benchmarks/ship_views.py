"""What looking at a ship run costs (issue 31 part 2): the same monolithic ship run with nothing,
and with ``--vtk``, ``--views`` and ``--animation`` at their defaults (a frame every
output.vtk_every or 1000 DEM steps; the views at the minimum speed and at the end), run one
after the other in fresh processes; prints the wall time of each run, the part spent on the
frames and views (the run's own count: reading the state, writing the VTK frames, drawing), the
overhead, the frame count and the file sizes, and whether the two CSVs are byte-identical (the
views only read the run's state).

Usage: ``python benchmarks/ship_views.py [--scene scenes/ship_small.toml] [--max-time 2]
[--animation OUT.gif|OUT.mp4] [--keep DIR]``
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def _run(args: list[str]) -> tuple[float, str]:
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "ridge_cli", "ship", *args],
                          capture_output=True, text=True, cwd=REPO_ROOT)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"ridge ship {' '.join(args)} failed:\n{proc.stderr}")
    return wall, proc.stderr


def _size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", type=Path, default=REPO_ROOT / "scenes" / "ship_small.toml")
    parser.add_argument("--max-time", type=float, default=2.0)
    parser.add_argument("--animation", default="bottom.gif",
                        help="animation file name (.gif or .mp4)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the outputs in DIR")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="ship_views_") as work:
        out = args.keep or Path(work)
        out.mkdir(parents=True, exist_ok=True)
        common = [str(args.scene.resolve()), "--max-time", str(args.max_time)]
        off_wall, _ = _run(common + ["-o", str(out / "off.csv"), "-q"])
        on_wall, err = _run(common + ["-o", str(out / "on.csv"), "--vtk", str(out / "vtk"),
                                      "--views", str(out / "views"), "--animation",
                                      str(out / args.animation)])
        line = next((row for row in err.splitlines() if row.startswith("views:")), "")
        drawn = float(line.rsplit("drawn in ", 1)[1].split(" s")[0]) if "drawn in" in line \
            else float("nan")
        same = (out / "off.csv").read_bytes() == (out / "on.csv").read_bytes()
        print(f"scene {args.scene.name}, {args.max_time:g} s simulated, "
              f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'default')}")
        print(f"  off: {off_wall:.1f} s wall")
        print(f"  on:  {on_wall:.1f} s wall ({line})")
        print(f"  frames and views inside the run: {drawn:.1f} s = "
              f"{100 * drawn / on_wall:.1f} % of its wall time; process difference "
              f"{on_wall - off_wall:+.1f} s ({100 * (on_wall - off_wall) / off_wall:+.1f} %)")
        print(f"  sizes: vtk {_size(out / 'vtk') / 1e6:.1f} MB, views "
              f"{_size(out / 'views') / 1e6:.2f} MB, animation "
              f"{_size(out / args.animation) / 1e6:.2f} MB")
        print(f"  CSV byte-identical with and without: {same}")
        return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
