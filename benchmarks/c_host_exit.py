"""Exit status of a plain C host over many runs of every FMU (issue 18: the C host exits 0).

Builds the ship-component FMUs and the small-scene ridge FMU, compiles ``tests/c_host/fmu_host.c``
and runs each FMU ``--runs`` times through it in a clean environment (no PYTHONPATH, no preload),
a few steps each. Prints one line per FMU: runs, exits 0, crashes (signal) with the signals seen,
and the wall time per run; exits non-zero if any run did not exit 0.

The crash this guards against was intermittent (about 1 in 50 to 1 in 10 runs, more under load):
scipy's C++ extension modules imported lazily after the FMU's native exit handler was armed had
their exit-time destructors run before the interpreter's finalisation (see
``models.fmu_runtime._rearm_native_exit``). A single test run cannot show that it is gone; this
does, with a count.

Usage: ``python benchmarks/c_host_exit.py [--runs 50] [--only Hydrostatics,Ridge]``
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from test_fmu_hosts import run_c_host  # noqa: E402  (the host protocol the tests use)

from models.fmu_adapter import build_fmu, fmu_names, load_component  # noqa: E402
from models.fmu_catalog import SHIP_COMPONENTS  # noqa: E402


def _inputs(cls, steps: int) -> dict[str, list[float]]:
    """Inputs that move the outputs: a ship going ahead near its waterline."""
    inputs = {}
    for i, (name, var) in enumerate(cls.signals("input")):
        leaf = name.split(".")[-1]
        base = {"vx": 1.2, "n": 8.0, "z": -0.12}.get(leaf, 0.0)
        scale = 1.0e3 if var.unit in ("N", "N.m") else 0.02
        inputs[name] = [base + scale * math.sin(0.9 * k + 0.7 * i) for k in range(steps + 1)]
    return inputs


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50, help="host runs per FMU (default 50)")
    parser.add_argument("--only", default="", help="comma-separated model identifiers")
    args = parser.parse_args(argv)
    only = {name for name in args.only.split(",") if name}
    failed = 0
    with tempfile.TemporaryDirectory(prefix="c_host_exit_") as work:
        cases = []
        for path in SHIP_COMPONENTS:
            name = fmu_names(path).model_identifier
            if not only or name in only:
                cls = load_component(path)
                cases.append((name, build_fmu(path, Path(work)), _inputs(cls, 3), 3, 0.05))
        if not only or "Ridge" in only:
            from fmu_ridge.build import build_ridge_fmu

            ridge = build_ridge_fmu(ROOT / "scenes" / "ship_small.toml",
                                    ROOT / "scenes" / "ridges" / "ship_small.npz",
                                    Path(work) / "Ridge.fmu")
            hull = {"hull.x": -2.18, "hull.y": 0.6, "hull.z": -0.12, "hull.vx": 0.37}
            cases.append(("Ridge", ridge, hull, 2, 0.004))
        for name, fmu, inputs, steps, h in cases:
            ok, signals = 0, []
            start = time.perf_counter()
            for _ in range(args.runs):
                try:
                    run_c_host(fmu, {}, inputs, steps, h, outputs=None)
                    ok += 1
                except AssertionError as exc:
                    signals.append(str(exc).split("\n", 1)[0].rsplit(" ", 1)[-1])
            wall = (time.perf_counter() - start) / args.runs
            failed += args.runs - ok
            print(f"{name:22s} runs {args.runs:4d}  exit 0: {ok:4d}  crashed: {args.runs - ok:3d}"
                  f"{'  statuses ' + ','.join(sorted(set(signals))) if signals else ''}"
                  f"  ({wall:.2f} s per run)", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
