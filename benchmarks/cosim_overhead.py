"""Co-simulation overhead of the ship–ridge system (issue 13 speed targets).

Prints one JSON line with:

* ``ridge_cycle_us``: one set-inputs / doStep / get-outputs cycle of the ridge FMU through fmpy
  with no DEM work (the hull far from the ridge, a communication step shorter than the DEM
  step still takes one DEM step, so this measures a step of the hull out of the rubble: the
  FMU and element overhead plus one DEM step of a quiescent ridge) — and the same cycle of the
  plain component (``component_cycle_us``), so the FMU share is their difference;
* for the scene's co-simulation at ``--step``: wall time in the ridge FMU's doStep (DEM and its
  element), in the other FMUs' doSteps, and the master's own time (input/output exchange,
  recording), with the overhead = (total - ridge doStep) / ridge doStep;
* the monolithic run's wall time over the same interval for comparison.

Usage: ``python benchmarks/cosim_overhead.py [--scene scenes/ship_small.toml] [--step 0.01]
[--time 0.5]``. Targets: overhead <= 5 % of the DEM time at the step that meets 1 %; ridge
cycle with no DEM work <= 100 us.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def ridge_cycle(fmu_path, scene, n=300):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from dem_core.io.ridgefile import load_ridge
    from fmu_ridge.ridge_element import RidgeForceElement
    md = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    x0, y0, z0 = scene.ship.initial_position
    x0 -= 2.0  # far from the rubble
    ins = [vr[f"hull.{k}"] for k in ("x", "y", "z", "vx")]
    outs = [vr[f"force.{k}"] for k in ("fx", "fy", "fz", "mx", "my", "mz")]
    fmu.setReal(ins, [x0, y0, z0, 0.0])
    fmu.exitInitializationMode()
    h = 1e-5  # one DEM step per cycle
    t = 0.0
    for _ in range(20):
        fmu.setReal(ins, [x0, y0, z0, 0.0])
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        t += h
        fmu.getReal(outs)
    w = time.perf_counter()
    for _ in range(n):
        fmu.setReal(ins, [x0, y0, z0, 0.0])
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        t += h
        fmu.getReal(outs)
    fmu_us = (time.perf_counter() - w) / n * 1e6
    fmu.terminate()
    fmu.freeInstance()
    ridge = load_ridge(ROOT / "scenes" / "ridges" / f"{scene.name}.npz")
    element = RidgeForceElement.from_scene(scene, ridge)
    element.set_inputs(hull__x=x0, hull__y=y0, hull__z=z0)
    element.initialize(0.0)
    t = 0.0
    for _ in range(20):
        element.step(t, h)
        t += h
    w = time.perf_counter()
    for _ in range(n):
        element["hull.x"] = x0
        element.step(t, h)
        t += h
        [element[f"force.{k}"] for k in ("fx", "fy", "fz", "mx", "my", "mz")]
    plain_us = (time.perf_counter() - w) / n * 1e6
    return fmu_us, plain_us


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", type=Path, default=ROOT / "scenes" / "ship_small.toml")
    parser.add_argument("--step", type=float, default=0.01, help="communication step, s")
    parser.add_argument("--time", type=float, default=0.5, help="simulated time, s")
    args = parser.parse_args(argv)
    from ridge_cosim.ship_run import build_ship_fmus, run_ship
    from dem_core.config.scene import load_scene
    scene = load_scene(args.scene)
    ridge = ROOT / "scenes" / "ridges" / f"{scene.name}.npz"
    with tempfile.TemporaryDirectory() as work:
        fmus = build_ship_fmus(scene, ridge, Path(work))
        fmu_us, plain_us = ridge_cycle(fmus["ridge"], scene)
        run_ship(scene, ridge, mode="monolithic", max_time=0.01)  # compile / warm caches
        mono = run_ship(scene, ridge, mode="monolithic", max_time=args.time)
        cosim = run_ship(scene, ridge, mode="cosim", step=args.step, max_time=args.time,
                         fmus=fmus)
    walls = cosim.info["do_step_wall_s"]
    ridge_s = walls["ridge"]
    others_s = sum(v for k, v in walls.items() if k != "ridge")
    total_s = cosim.info["wall_s"]
    print(json.dumps(dict(
        scene=scene.name, step=args.step, simulated_s=args.time,
        threads=int(os.environ.get("NUMBA_NUM_THREADS", "0")) or None,
        ridge_cycle_us=round(fmu_us, 1), component_cycle_us=round(plain_us, 1),
        cosim_wall_s=round(total_s, 3), ridge_do_step_s=round(ridge_s, 3),
        other_fmus_do_step_s=round(others_s, 4),
        master_and_setup_s=round(total_s - ridge_s - others_s, 3),
        overhead_vs_ridge=round((total_s - ridge_s) / ridge_s, 4),
        overhead_excluding_setup=round(others_s / ridge_s, 4),
        monolithic_wall_s=round(mono.info["wall_time"], 3),
        cosim_vs_monolithic=round(total_s / mono.info["wall_time"], 3),
    )))
    return 0


if __name__ == "__main__":
    sys.exit(main())
