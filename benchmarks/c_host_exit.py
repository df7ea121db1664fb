"""Exit status of FMI hosts over many runs of every FMU (issue 18: the C host exits 0; issue 32:
so do hosts that delete the unzipped FMU before they unload it, and ecos).

Builds the ship-component FMUs and the small-scene ridge FMU and runs each FMU ``--runs`` times
in a clean environment (no PYTHONPATH, no preload), a few steps each, in one of the hosts:

* ``c`` -- ``tests/support/c_host/fmu_host.c``: dlopen, the steps, fmi2FreeInstance, dlclose, exit;
* ``c-delete`` -- the same host deleting the unzipped FMU after fmi2Terminate, before
  fmi2FreeInstance, dlclose and exit, with the resource URI spelled ``file:////<dir>`` as ecos
  0.7.2 spells it (``--delete-before-free --uri-extra-slash``);
* ``ecos`` -- ``ecos simulate --path X.fmu`` (ecospy 0.7.2's CLI: ``pip install ecospy tbb``;
  its binary needs ``libtbb.so.12``, which ``tbb`` installs into the environment's ``lib``), 1 s
  at 0.05 s (ridge: 0.1 s at 0.01 s), inputs at their start values; ecos unzips into
  ``/tmp/ecos_<model>_<uuid>`` and deletes that folder before exit.

Prints one line per FMU: runs, exits 0, crashes with the statuses seen, wall time per run;
exits non-zero if any run did not exit 0.

The crashes this guards against: (issue 18) scipy's C++ extension modules imported lazily after
the FMU's native exit handler was armed had their exit-time destructors run before the
interpreter's finalisation (the handler is now registered again after any FMI call that loaded
libraries, see ``models.fmu_native``); (issue 32) the handler re-opened the FMU binary by a path
spelled from the resource URI, which found nothing once ecos or OMSimulator had deleted the
unzipped FMU, and pythonfmu's own late teardown then crashed (ecos: Hydrostatics 13 of 20 exits
rc 139). A single test run cannot show either is gone; this does, with a count.

Usage: ``python benchmarks/c_host_exit.py [--runs 50] [--host c|c-delete|ecos] [--ecos PATH]
[--only Hydrostatics,Ridge]``
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.support.fmu_hosts import CLEAN_ENVIRONMENT, run_c_host  # noqa: E402  (the tests' host)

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


def ecos_command(binary: str | None) -> tuple[list[str], dict[str, str]]:
    """The ecos CLI (``binary``, default: the installed ecospy's) and the environment it runs in
    (``LD_LIBRARY_PATH`` = the folder with libtbb, from the ``tbb`` package of its environment)."""
    import importlib.util

    if binary is None:
        spec = importlib.util.find_spec("ecospy")
        if spec is None or not spec.submodule_search_locations:
            raise SystemExit("--host ecos: ecospy is not installed (pip install ecospy tbb), or "
                             "name its binary with --ecos")
        binary = str(Path(list(spec.submodule_search_locations)[0]) / "binaries" / "ecos")
    path = Path(binary).resolve()
    if not os.access(path, os.X_OK):
        path.chmod(0o755)  # the wheel ships it without the executable bit
    env = dict(CLEAN_ENVIRONMENT)
    # .../lib/python3.X/site-packages/ecospy/binaries/ecos -> .../lib
    for lib in (path.parents[4] if len(path.parents) > 4 else path.parent, Path(sys.prefix) / "lib"):
        if any(lib.glob("libtbb.so.12*")):
            env["LD_LIBRARY_PATH"] = str(lib)
            break
    return [str(path)], env


def run_ecos(binary: str | None, fmu: Path, stop: float, step: float) -> int:
    command, env = ecos_command(binary)
    with tempfile.TemporaryDirectory(prefix="ecos_exit_") as work:
        result = subprocess.run(command + ["simulate", "--path", str(fmu), "--stopTime", str(stop),
                                           "--stepSize", str(step), "--noCsv"],
                                capture_output=True, text=True, env=env, cwd=work, timeout=600)
    return result.returncode


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50, help="host runs per FMU (default 50)")
    parser.add_argument("--host", choices=("c", "c-delete", "ecos"), default="c",
                        help="the host (module docstring; default c)")
    parser.add_argument("--only", default="", help="comma-separated model identifiers")
    parser.add_argument("--ecos", default=None, metavar="PATH",
                        help="--host ecos: the ecos binary (default: the installed ecospy's)")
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
            ok, statuses = 0, []
            start = time.perf_counter()
            for _ in range(args.runs):
                if args.host == "ecos":
                    stop, step = (0.1, 0.01) if name == "Ridge" else (1.0, 0.05)
                    rc = run_ecos(args.ecos, fmu, stop, step)
                    ok += rc == 0
                    if rc:
                        statuses.append(str(rc))
                    continue
                try:
                    run_c_host(fmu, {}, inputs, steps, h, outputs=None,
                               delete_before_free=args.host == "c-delete",
                               uri_extra_slash=args.host == "c-delete")
                    ok += 1
                except AssertionError as exc:
                    statuses.append(str(exc).split("\n", 1)[0].rsplit(" ", 1)[-1])
            wall = (time.perf_counter() - start) / args.runs
            failed += args.runs - ok
            print(f"{args.host:8s} {name:22s} runs {args.runs:4d}  exit 0: {ok:4d}  crashed: "
                  f"{args.runs - ok:3d}"
                  f"{'  statuses ' + ','.join(sorted(set(statuses))) if statuses else ''}"
                  f"  ({wall:.2f} s per run)", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
