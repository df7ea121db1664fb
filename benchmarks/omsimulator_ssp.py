"""The SSP that ``ridge ship --ssp`` writes, run in OMSimulator (issue 32): rc and the ship's
speed against libcosim and the fmpy Jacobi master, over many runs.

OMSimulator is not installable from the package index (its sdist downloads binaries while it
builds), so this script builds it from its public source, then runs the written SSP in it:

    # build (minutes of cmake and ninja; needs cmake, a C/C++ compiler, ninja or make):
    # OMS_REPO and THIRD_PARTY_REPO are git clones of OpenModelica/OMSimulator and
    # OpenModelica/OMSimulator-3rdParty (the tag's 3rdParty submodule commit is taken from
    # the second)
    python benchmarks/omsimulator_ssp.py build --oms-repo OMS_REPO \\
        --third-party-repo THIRD_PARTY_REPO [--tag v3.0.0] [--out DIR] [--jobs 2]

    # run the ship_small SSP (Jacobi, 0.01 s steps) --runs times for --stop s
    python benchmarks/omsimulator_ssp.py run --omsimulator DIR/install/bin/OMSimulator \\
        [--runs 10] [--stop 1.0]

``run`` builds the ship_small FMUs for a Jacobi master (``ridge_cosim.ship_run.build_ship_fmus``),
writes the SSP (``ridge_cosim.osp.write_ssp``, as ``ridge ship --ssp`` does), computes the reference
curves with libcosim (``run_ship`` mode osp) and the fmpy Jacobi master (mode cosim), then runs
``OMSimulator ship.ssp --stopTime --stepSize --resultFile --tempDir`` (its FixedStepMaster
``oms-ma`` from the SSP's annotation) and prints per run: exit status, wall time, the largest
|vx - libcosim| over the run, and whether the temporary folder was left behind. Exits 1 when a
run does not exit 0 or differs by more than 1e-6 m/s. Asserts nothing else (hosts live here,
not in the tests; the suite runs the same SSP in ecos, tests/ridge_cosim/test_ssp_hosts.py).
"""
from __future__ import annotations

import argparse
import csv
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "ship_small.toml"
RIDGE = ROOT / "scenes" / "ridges" / "ship_small.npz"
STEP = 0.01
TOLERANCE = 1e-6     # m/s, the bound against libcosim


def _git(repo, *args) -> str:
    run = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True)
    if run.returncode != 0:
        sys.exit(f"git {' '.join(args)} in {repo}: {run.stderr.strip() or run.returncode}")
    return run.stdout


def _export(repo, commit, dest: Path, *exclude: str) -> None:
    """``git archive`` of ``commit`` into ``dest`` (large test references, often absent from a
    shallow or partial clone, left out)."""
    dest.mkdir(parents=True, exist_ok=True)
    spec = ["--", "."] + [f":(exclude){e}" for e in exclude]
    archive = subprocess.Popen(["git", "-C", str(repo), "archive", commit, *spec],
                               stdout=subprocess.PIPE)
    subprocess.run(["tar", "-x", "-C", str(dest)], stdin=archive.stdout, check=True)
    if archive.wait() != 0:
        sys.exit(f"git archive {commit} of {repo} failed")


def build(args) -> int:
    out = Path(args.out).resolve()
    src, work, prefix = out / "src", out / "build", out / "install"
    tree = _git(args.oms_repo, "ls-tree", args.tag, "3rdParty").split()
    if len(tree) < 3 or tree[1] != "commit":
        sys.exit(f"--tag {args.tag}: no 3rdParty submodule in {args.oms_repo}")
    third_party = tree[2]
    print(f"OMSimulator {args.tag}, 3rdParty {third_party[:12]} -> {out}", flush=True)
    if src.exists():
        shutil.rmtree(src)
    _export(args.oms_repo, args.tag, src, "testsuite")
    _export(args.third_party_repo, third_party, src / "3rdParty")
    generator = ["-G", "Ninja"] if shutil.which("ninja") else []
    t0 = time.perf_counter()
    subprocess.run(["cmake", "-S", str(src), "-B", str(work), *generator,
                    "-DCMAKE_BUILD_TYPE=Release", f"-DCMAKE_INSTALL_PREFIX={prefix}"], check=True)
    subprocess.run(["cmake", "--build", str(work), "-j", str(args.jobs)], check=True)
    subprocess.run(["cmake", "--install", str(work)], check=True)
    binary = prefix / "bin" / "OMSimulator"
    print(f"built in {time.perf_counter() - t0:.0f} s: {binary}")
    return 0 if binary.exists() else 1


def _result_vx(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(time, ship vx) columns of an OMSimulator CSV result (signals named <root>.ship.state.vx
    or ship.state.vx, depending on --stripRoot)."""
    with open(path, encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    head = [h.strip() for h in rows[0]]
    t = head.index("time")
    (vx,) = [i for i, h in enumerate(head) if h == "ship.state.vx" or h.endswith(".ship.state.vx")]
    data = np.array([[float(r[t]), float(r[vx])] for r in rows[1:] if r], dtype=float)
    return data[:, 0], data[:, 1]


def run(args) -> int:
    from ridge_cosim.osp import write_ssp
    from ridge_cosim.ship_run import build_ship_fmus, run_ship, ship_network
    from dem_core.config.scene import load_scene

    binary = Path(args.omsimulator).resolve()
    if not binary.is_file():
        sys.exit(f"--omsimulator: {binary} is not a file (build it first: see --help)")
    version = subprocess.run([str(binary), "--version"], capture_output=True, text=True)
    print(f"OMSimulator: {binary} ({(version.stdout or version.stderr).strip()})")
    scene = load_scene(SCENE)
    with tempfile.TemporaryDirectory(prefix="oms_ssp_") as tmp:
        tmp = Path(tmp)
        fmus = build_ship_fmus(scene, RIDGE, tmp / "fmus", coupling="jacobi")
        ssp = write_ssp(ship_network(scene, fmus, coupling="jacobi"), tmp / "ship.ssp",
                        name=scene.name, stop_time=args.stop, step=STEP, coupling="jacobi")
        references = {}
        for mode in ("osp", "cosim"):
            t0 = time.perf_counter()
            ref = run_ship(scene, RIDGE, mode=mode, coupling="jacobi", step=STEP,
                           max_time=args.stop, fmus=fmus)
            references[mode] = (np.asarray(ref["time"]), np.asarray(ref["vx"]))
            print(f"reference {mode}: {time.perf_counter() - t0:.1f} s, "
                  f"vx({ref['time'][-1]:.2f} s) = {ref['vx'][-1]:.9f} m/s")
        ref_t, ref_vx = references["osp"]
        gap = np.max(np.abs(np.interp(references["cosim"][0], ref_t, ref_vx)
                            - references["cosim"][1]))
        print(f"fmpy Jacobi against libcosim: max |dvx| = {gap:.3g} m/s")
        failures = 0
        print("run  rc  wall s  rows  max |vx - libcosim| m/s  temp folder left")
        for k in range(1, args.runs + 1):
            work = tmp / f"run{k}"
            work.mkdir()
            temp = work / "temp"
            result = work / "result.csv"
            t0 = time.perf_counter()
            proc = subprocess.run([str(binary), str(ssp), f"--stopTime={args.stop}",
                                   f"--stepSize={STEP}", f"--resultFile={result}",
                                   f"--tempDir={temp}", "--mode=cs"], cwd=work,
                                  capture_output=True, text=True, timeout=args.timeout)
            wall = time.perf_counter() - t0
            diff, rows = float("nan"), 0
            if result.exists():
                t, vx = _result_vx(result)
                rows = len(t)
                inside = t <= ref_t[-1] + 1e-9
                diff = float(np.max(np.abs(vx[inside] - np.interp(t[inside], ref_t, ref_vx))))
            left = temp.exists() and any(temp.iterdir())
            ok = proc.returncode == 0 and rows > 0 and diff <= TOLERANCE
            failures += not ok
            print(f"{k:3d}  {proc.returncode:3d}  {wall:6.1f}  {rows:4d}  {diff:23.3g}  "
                  f"{'yes' if left else 'no'}", flush=True)
            if not ok and args.verbose:
                print(proc.stdout[-3000:], proc.stderr[-3000:], sep="\n")
        print(f"{args.runs - failures}/{args.runs} runs rc 0 and within {TOLERANCE:g} m/s of "
              f"libcosim over {args.stop} s")
    return 1 if failures else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog=__doc__.split("\n\n", 1)[1])
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build OMSimulator from its source")
    b.add_argument("--oms-repo", required=True, help="git clone of OpenModelica/OMSimulator")
    b.add_argument("--third-party-repo", required=True,
                   help="git clone of OpenModelica/OMSimulator-3rdParty")
    b.add_argument("--tag", default="v3.0.0", help="OMSimulator tag (default v3.0.0; the "
                   "current head needs SUNDIALS 7)")
    b.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "omsimulator"),
                   help="folder for src/, build/ and install/")
    b.add_argument("--jobs", type=int, default=2, help="parallel compile jobs")
    r = sub.add_parser("run", help="run the written SSP in OMSimulator")
    r.add_argument("--omsimulator", required=True, help="the OMSimulator binary")
    r.add_argument("--runs", type=int, default=10)
    r.add_argument("--stop", type=float, default=1.0, help="simulated s per run")
    r.add_argument("--timeout", type=float, default=600.0, help="s per run before it counts "
                   "as hung")
    r.add_argument("-v", "--verbose", action="store_true", help="print a failed run's output")
    args = parser.parse_args(argv)
    return build(args) if args.command == "build" else run(args)


if __name__ == "__main__":
    sys.exit(main())
