"""Print the Table 9 hull's hydrostatics: floating position, stability, wetted surface, table build and
lookup cost, and the table's interpolation error against exact clipping at off-grid points.

    python benchmarks/hull_hydrostatics.py
"""
from __future__ import annotations

import math
import time

import numpy as np

from models.hull import TABLE9_INITIAL_CG_Z, TABLE9_MASS, HullParameters, default_hull_dir, load_hull
from models.hydrostatics import HydrostaticTable, equilibrium, wetted_surface

RHO = 1000.0


def main() -> None:
    params = HullParameters()
    print("hull parameters:", ", ".join(f"{k}={v}" for k, v in vars(params).items()))
    hull = load_hull(default_hull_dir())
    for part in hull.parts:
        print(f"  {part.name:9s} volume {part.volume:.4f} m3  centroid {np.round(part.centroid, 4)}"
              f"  {len(part.triangles)} triangles")
    t0 = time.perf_counter()
    table = HydrostaticTable.build(hull)
    t_build = time.perf_counter() - t0
    print(f"table {table.volume.shape} nodes built in {t_build:.2f} s")
    target = TABLE9_MASS / RHO
    v_design = table.exact(TABLE9_INITIAL_CG_Z, 0.0, 0.0)[0]
    print(f"displacement at the Table 9 initial state (CG z {TABLE9_INITIAL_CG_Z} m, level): "
          f"{v_design:.5f} m3 vs {target:.5f} m3 needed ({100 * (v_design / target - 1):+.3f} %)")
    eq = equilibrium(table, TABLE9_MASS, rho_water=RHO)
    print(f"equilibrium: CG z {eq.z:.5f} m, draft {eq.draft:.5f} m, pitch {math.degrees(eq.pitch):.4f} deg "
          f"(trim {1000 * eq.trim:.2f} mm over L_oa), GM_T {eq.gm_t:.4f} m, GM_L {eq.gm_l:.3f} m")
    print(f"wetted surface at equilibrium: {wetted_surface(hull, eq.z, eq.pitch, 0.0):.4f} m2")
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(table.z[1], table.z[-2], 300), rng.uniform(table.pitch[1], table.pitch[-2], 300),
                rng.uniform(table.roll[1], table.roll[-2], 300)]
    err = np.array([np.subtract(table.volume_moments(*p), table.exact(*p)) for p in pts])
    print(f"spline vs exact clip, 300 off-grid points: max |dV| {np.abs(err[:, 0]).max():.2e} m3 "
          f"({np.abs(err[:, 0]).max() / target:.1e} of V), max |dS_x| {np.abs(err[:, 1]).max():.2e} m4, "
          f"max |dS_y| {np.abs(err[:, 2]).max():.2e} m4")
    t0 = time.perf_counter()
    for p in pts:
        table.evaluate(*p)
    t_eval = (time.perf_counter() - t0) / len(pts)
    t0 = time.perf_counter()
    for p in pts[:50]:
        table.exact(*p)
    t_exact = (time.perf_counter() - t0) / 50
    print(f"lookup {1e6 * t_eval:.1f} us per call (spline), exact clip {1e6 * t_exact:.1f} us per call")


if __name__ == "__main__":
    main()
