"""Example: the small ship scene through its shipped ridge (163 pieces), monolithic, the first
--time seconds; the Python API behind `ridge ship`.

    python examples/ship_through_small_ridge.py [--time 1.0] [--sleep-speed 0.003]

Prints the minimum surge speed and the peak ridge force on the hull.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ridge_cosim.ship_run import run_ship
from dem_core.config.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--time", type=float, default=1.0, help="simulated time in s")
    parser.add_argument("--sleep-speed", type=float, default=None,
                        help="sleeping pieces below this speed (m/s; default: the scene's)")
    args = parser.parse_args(argv)
    scene = load_scene(ROOT / "scenes" / "ship_small.toml")
    result = run_ship(scene, ROOT / "scenes" / "ridges" / "ship_small.npz", max_time=args.time,
                      sleep_speed=args.sleep_speed)
    vx, fx = np.asarray(result["vx"]), np.asarray(result["ridge_fx"])
    print(f"{len(vx)} rows to t = {result['time'][-1]:.2f} s: minimum speed {vx.min():.4f} m/s, "
          f"peak ridge fx {fx.min():.2f} N")
    return result


if __name__ == "__main__":
    main()
