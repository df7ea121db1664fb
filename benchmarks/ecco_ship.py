"""libcosim's ECCO adaptive step on the small ship–ridge scene, against the monolithic run.

ECCO (Sadjina & Pedersen 2020) controls the step from the energy residual of power bonds; here
one bond: ship surge velocity <-> ridge surge force (ridge_cosim.osp.run_ecco). Prints, per tolerance,
the number of steps, the RMS surge-velocity difference to the monolithic run, the step sizes
taken and the wall time, as JSON lines.

Usage: python benchmarks/ecco_ship.py [--time 0.3] [--tolerance 1e-3 1e-4]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--time", type=float, default=0.3, help="simulated time, s")
    parser.add_argument("--step", type=float, default=0.01, help="initial step, s")
    parser.add_argument("--tolerance", type=float, nargs="+", default=[1e-3, 1e-4])
    args = parser.parse_args(argv)
    from ridge_cosim.osp import run_ecco
    from ridge_cosim.ship_run import SIGNALS, build_ship_fmus, run_ship
    from dem_core.config.scene import load_scene
    scene = load_scene(ROOT / "scenes" / "ship_small.toml")
    ridge = ROOT / "scenes" / "ridges" / "ship_small.npz"
    mono = run_ship(scene, ridge, mode="monolithic", max_time=args.time, output_every=1)
    with tempfile.TemporaryDirectory() as work:
        fmus = build_ship_fmus(scene, ridge, Path(work))
        recorded = [f"{i}.{s}" for i, s in SIGNALS.values() if i in fmus]
        for tol in args.tolerance:
            w = time.perf_counter()
            r, stats = run_ecco(scene, fmus, args.step, args.time, recorded, tolerance=tol)
            wall = time.perf_counter() - w
            ref = np.interp(r["time"], mono["time"], mono["vx"])
            steps = np.diff(np.concatenate([[0.0], r["time"]]))
            print(json.dumps(dict(
                tolerance=tol, steps=stats["accepted_steps"],
                rms_vx=float(np.sqrt(np.mean((r["ship.state.vx"] - ref) ** 2))),
                min_step=float(steps.min()), max_step=float(steps.max()),
                wall_s=round(wall, 2), monolithic_wall_s=round(mono.info["wall_time"], 2),
                dem_dt=mono.info["dem_dt"])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
