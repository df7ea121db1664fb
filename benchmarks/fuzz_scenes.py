"""Scene fuzzing (issue 19): mutate every scene field of every shipped scene and run the CLI on it.

    NUMBA_NUM_THREADS=1 python benchmarks/fuzz_scenes.py [--timeout 120] [--budget 1200]
        [--scenes punch_small ship_small ...] [--out DIR] [-v]

For each shipped scene (scenes/*.toml), for every field the scene's kind accepts
(dem_core.scene.SCENE_FIELDS, present in the file or not), each mutation of
:data:`MUTATIONS` (NaN, +inf, -inf, 0, -1, 1e300, -1e300, 1e-300, a wrong type; strings and
lists get a wrong type and an empty value) is written into a copy of the scene and run through
the CLI in a worker subprocess:

- punch scenes: ``ridge punch SCENE -o out.csv --plot out.png --allow-short`` (the ridge is built
  first, then punched);
- ship scenes: ``ridge build SCENE -o ridge.npz --allow-short``, and for [ship] / [ship.propeller]
  fields ``ridge ship SCENE --ridge <the unmutated scene's ridge> -o out.csv``.

So that thousands of runs fit in minutes, each scene is first shortened (never for the field
being mutated): creation.max_time, punch.max_time, ship.max_time = 0.02 s simulated (a few hundred
steps at most), ridge.length cut so that the creation has at most about 150 pieces (the punch
diameter and the ship's path kept inside), and punch.height = 10 m (the shortened creation leaves
the rubble on its placement grid, deeper than the keel; a shorter punch would be refused as
fully submerged at the end). Workers are long-lived subprocesses that run
``ridge_cli.main.main`` for one case at a time (startup paid once); a worker that dies (a crash:
signal, rc 134/139) or passes --timeout on a case (a hang) is replaced and the case counted.

Outcome classes (one line each, with the count):

- ``refused``: exit 2 with one line on stderr (invalid input named, or a run refused before it
  starts);
- ``stopped``: exit 1 with one line (a run that could not go on, its cause named);
- ``ok``: exit 0, every output present, finite and in range (ridge pieces inside the scene
  domain, statistics finite; CSV values finite, depth and forces bounded);
- failures: ``crash``, ``hang``, ``traceback`` (an error that is not one line),
  ``bad-output`` (exit 0 with non-finite or out-of-range output, or a missing output),
  ``left-files`` (a temporary or partial file left after a failed run).

Exit status 1 if any failure class is non-empty. --budget s stops starting new cases after that
much wall time (the counts then cover the cases run, and say so).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"
SHORT_TIME = 0.02
MAX_PIECES = 150

MUTATIONS = {
    "nan": math.nan, "+inf": math.inf, "-inf": -math.inf, "0": 0.0, "-1": -1.0,
    "1e300": 1e300, "-1e300": -1e300, "1e-300": 1e-300, "wrong type": "text",
}
INT_MUTATIONS = dict(MUTATIONS, **{"0": 0, "-1": -1, "2**62": 2**62})
TEXT_MUTATIONS = {"wrong type": 1.0, "empty": ""}
LIST_MUTATIONS = {"wrong type": "text", "empty": [], "nan": [math.nan, 0.0, 0.0],
                  "1e300": [1e300, 0.0, 0.0], "-1e300": [-1e300, 0.0, 0.0]}
FAILURES = ("crash", "hang", "traceback", "bad-output", "left-files")


# --------------------------------------------------------------------------- the worker
WORKER = r"""
import contextlib, io, json, sys, traceback, warnings
from ridge_cli.main import main
out = sys.stdout
for line in sys.stdin:
    case = json.loads(line)
    err, std = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        try:
            rc = main(case["argv"])
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else 2
        except BaseException:
            traceback.print_exc()
            rc = -1000
    out.write(json.dumps({"rc": rc, "stderr": err.getvalue()}) + "\n")
    out.flush()
"""


class Worker:
    def __init__(self):
        env = dict(os.environ, NUMBA_NUM_THREADS=os.environ.get("NUMBA_NUM_THREADS", "1"))
        self.proc = subprocess.Popen([sys.executable, "-c", WORKER], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     cwd=ROOT, env=env, bufsize=1)

    def run(self, argv, timeout):
        """{"rc", "stderr"} of one CLI call; "crash" / "hang" replace rc when the worker died
        or did not answer in time."""
        self.proc.stdin.write(json.dumps({"argv": argv}) + "\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not ready:
            self.proc.kill()
            self.proc.wait()
            return {"rc": "hang", "stderr": ""}
        line = self.proc.stdout.readline()
        if not line:
            rc = self.proc.wait()
            return {"rc": "crash", "stderr": f"worker died, return code {rc}: "
                    + self.proc.stderr.read()[-500:]}
        return json.loads(line)

    def alive(self):
        return self.proc.poll() is None

    def close(self):
        if self.alive():
            self.proc.stdin.close()
            self.proc.wait(timeout=30)


# --------------------------------------------------------------------------- scenes
def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(v)


def dump(data: dict) -> str:
    lines = []
    for section, table in data.items():
        if section == "ship.propeller":
            continue
        lines.append(f"[{section}]")
        sub = None
        for key, value in table.items():
            if isinstance(value, dict):
                sub = (key, value)
                continue
            lines.append(f"{key} = {toml_value(value)}")
        lines.append("")
        if sub is not None:
            lines.append(f"[{section}.{sub[0]}]")
            lines.extend(f"{k} = {toml_value(v)}" for k, v in sub[1].items())
            lines.append("")
    return "\n".join(lines)


def table_of(data: dict, section: str) -> dict:
    if section == "ship.propeller":
        return data["ship"].setdefault("propeller", {})
    return data.setdefault(section, {})


def shortened(data: dict, base_dir: Path, skip: str | None) -> dict:
    """The scene made quick to run (module docstring), leaving the field ``skip`` alone."""
    from dem_core.scene import parse_scene
    data = json.loads(json.dumps(data))
    kind = data["scene"]["kind"]
    for path in ("creation.max_time", "punch.max_time", "ship.max_time"):
        section, key = path.split(".")
        if path != skip and (section in data or section == "creation"):
            if section == "punch" and kind != "punch":
                continue
            if section == "ship" and kind != "ship":
                continue
            table_of(data, section)[key] = SHORT_TIME
    if kind == "punch" and skip != "punch.height":
        # the shortened creation leaves the rubble on its placement grid, deeper than the keel:
        # a tall punch keeps the punch run possible (its top above water at the end)
        data["punch"]["height"] = 10.0
    if skip != "ridge.length":
        scene = parse_scene(data, base_dir=base_dir)
        count = scene.particle_count()
        if count > MAX_PIECES:
            length = scene.ridge.length * MAX_PIECES / count
            if scene.punch is not None:
                length = max(length, 2.0 * scene.punch.diameter)
            data["ridge"]["length"] = length
            if kind == "punch":
                for key in ("position_y",):
                    data["punch"].pop(key, None)
            if kind == "ship" and "ship.initial_position" != skip:
                pos = list(data["ship"]["initial_position"])
                pos[1] = 0.5 * length
                data["ship"]["initial_position"] = pos
    return data


def cases_for(scene_path: Path):
    """(field path, mutation name, value) for every field of the scene's kind."""
    from dem_core.scene import SCENE_FIELDS
    with open(scene_path, "rb") as fh:
        data = tomllib.load(fh)
    kind = data["scene"]["kind"]
    sections = {"scene", "water", "ridge", "creation", "output"}
    if kind == "punch":
        sections.add("punch")
    if kind == "ship":
        sections |= {"ship", "ship.propeller"}
    for spec in SCENE_FIELDS:
        if spec.section not in sections:
            continue
        if spec.kind == "float":
            mutations = MUTATIONS
        elif spec.kind == "int":
            mutations = INT_MUTATIONS
        elif spec.kind in ("vec3", "effects"):
            mutations = LIST_MUTATIONS
        else:
            mutations = TEXT_MUTATIONS
        for name, value in mutations.items():
            yield spec.path, name, value


# --------------------------------------------------------------------------- checks
def check_csv(path: Path, kind: str) -> str | None:
    import numpy as np
    if not path.is_file():
        return f"{path.name} missing"
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    if len(lines) < 2:
        return f"{path.name}: no rows"
    header = lines[0].split(",")
    data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    if not np.all(np.isfinite(data)):
        return f"{path.name}: non-finite values"
    col = {name: data[:, i] for i, name in enumerate(header)}
    if kind == "punch":
        if np.max(np.abs(col["depth"])) > 1e3 or np.max(np.abs(col["force"])) > 1e12:
            return f"{path.name}: depth or force out of range"
    else:
        if np.max(np.abs(col["vx"])) > 100.0 or np.max(np.abs(col["x"])) > 1e5:
            return f"{path.name}: ship speed or position out of range"
    return None


def check_ridge(path: Path) -> str | None:
    import numpy as np
    from dem_core.ridgefile import load_ridge
    if not path.is_file():
        return f"{path.name} missing"
    ridge = load_ridge(path)          # refuses non-finite arrays
    creation = ridge.metadata.get("creation", {})
    for key in ("keel_depth", "porosity", "keel_width", "width_ice_underside"):
        value = creation.get(key)
        if value is None or not math.isfinite(value):
            return f"{path.name}: statistic {key} = {value}"
    if not (0.0 <= creation["porosity"] < 1.0):
        return f"{path.name}: porosity {creation['porosity']}"
    if np.max(np.abs(ridge.arrays["position"])) > 1e4:
        return f"{path.name}: a piece {np.max(np.abs(ridge.arrays['position'])):.3g} m away"
    return None


def classify(result: dict, outputs: list[tuple[Path, str]], folder: Path,
             keep: set[str]) -> tuple[str, str]:
    rc, err = result["rc"], result["stderr"]
    if rc in ("crash", "hang"):
        return rc, err.strip()[-300:]
    if isinstance(rc, int) and (rc < 0 or rc in (134, 139)):
        return "crash", f"rc {rc}"
    lines = [ln for ln in err.splitlines() if ln.strip() and ": warning: " not in ln]
    left = sorted(p.name for p in folder.iterdir() if p.name not in keep)
    if rc == 0:
        hidden = [name for name in left if name.startswith(".")]
        if hidden:
            return "left-files", f"{hidden} after a successful run"
        for path, kind in outputs:
            problem = check_ridge(path) if kind == "ridge" else check_csv(path, kind)
            if problem:
                return "bad-output", problem
        return "ok", ""
    if "Traceback" in err or len(lines) != 1:
        return "traceback", err.strip()[-300:]
    if left:
        return "left-files", f"{left} after rc {rc}: {lines[0][:200]}"
    if rc == 2:
        return "refused", lines[0]
    if rc == 1:
        return "stopped", lines[0]
    return "traceback", f"unexpected rc {rc}: {lines[0][:200]}"


# --------------------------------------------------------------------------- main
def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="*", default=None, metavar="NAME",
                        help="scene names (default: every scenes/*.toml)")
    parser.add_argument("--timeout", type=float, default=120.0,
                        help="seconds one case may take before it counts as a hang (default 120)")
    parser.add_argument("--budget", type=float, default=1200.0,
                        help="stop starting cases after this many seconds (default 1200)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write every case's outcome as JSON lines to this file")
    parser.add_argument("-v", "--verbose", action="store_true", help="print every case")
    args = parser.parse_args()

    names = args.scenes or sorted(p.stem for p in SCENES.glob("*.toml"))
    work = Path(tempfile.mkdtemp(prefix="ridge-fuzz-"))
    worker = Worker()
    counts: Counter = Counter()
    examples: dict[str, list[str]] = {}
    records = []
    start = time.perf_counter()
    total = 0
    stopped_early = False
    try:
        plan = []
        for name in names:
            path = SCENES / f"{name}.toml"
            with open(path, "rb") as fh:
                base = tomllib.load(fh)
            plan.extend((name, base, field, m, v) for field, m, v in cases_for(path))
        base_ridges: dict[str, Path] = {}
        for name, base, field, mutation, value in plan:
            if time.perf_counter() - start > args.budget:
                stopped_early = True
                break
            total += 1
            case_dir = work / f"case{total}"
            case_dir.mkdir()
            kind = base["scene"]["kind"]
            data = shortened(base, SCENES, field)
            section, key = field.rsplit(".", 1)
            table_of(data, section)[key] = value
            scene_file = case_dir / "scene.toml"
            scene_file.write_text(dump(data))
            keep = {"scene.toml"}
            if kind == "punch":
                argv = ["punch", str(scene_file), "-o", str(case_dir / "out.csv"), "--plot",
                        str(case_dir / "out.png"), "-q", "--allow-short"]
                outputs = [(case_dir / "out.csv", "punch")]
            elif section in ("ship", "ship.propeller"):
                if name not in base_ridges:
                    ridge = work / f"{name}_base.npz"
                    base_file = work / f"{name}_base.toml"
                    base_file.write_text(dump(shortened(base, SCENES, None)))
                    r = worker.run(["build", str(base_file), "-o", str(ridge), "-q",
                                    "--allow-short"], args.timeout)
                    if not worker.alive():
                        worker = Worker()
                    if r["rc"] != 0:
                        raise SystemExit(f"base ridge of {name} failed: {r}")
                    base_ridges[name] = ridge
                argv = ["ship", str(scene_file), "--ridge", str(base_ridges[name]), "-o",
                        str(case_dir / "out.csv"), "-q"]
                outputs = [(case_dir / "out.csv", "ship")]
            else:
                argv = ["build", str(scene_file), "-o", str(case_dir / "ridge.npz"), "-q",
                        "--allow-short"]
                outputs = [(case_dir / "ridge.npz", "ridge")]
            t0 = time.perf_counter()
            result = worker.run(argv, args.timeout)
            if not worker.alive():
                worker = Worker()
            outcome, detail = classify(result, outputs, case_dir, keep)
            counts[outcome] += 1
            examples.setdefault(outcome, [])
            if len(examples[outcome]) < 3:
                examples[outcome].append(f"{name} {field} = {mutation}: {detail[:240]}")
            record = dict(scene=name, field=field, mutation=mutation, outcome=outcome,
                          detail=detail, wall_s=round(time.perf_counter() - t0, 3))
            records.append(record)
            if args.verbose:
                print(json.dumps(record), flush=True)
            shutil.rmtree(case_dir, ignore_errors=True)
    finally:
        worker.close()
        shutil.rmtree(work, ignore_errors=True)
    wall = time.perf_counter() - start
    if args.out is not None:
        args.out.write_text("".join(json.dumps(r) + "\n" for r in records))
    print(f"fuzz_scenes: {total} mutations of {len(names)} scenes ({', '.join(names)}) in "
          f"{wall:.0f} s" + (" (stopped at --budget: not every case ran)" if stopped_early
                             else ""))
    for outcome in ("refused", "stopped", "ok") + FAILURES:
        line = f"  {outcome:11s} {counts.get(outcome, 0):5d}"
        if outcome in FAILURES and counts.get(outcome):
            line += "   e.g. " + " | ".join(examples[outcome])
        print(line)
    failed = sum(counts.get(k, 0) for k in FAILURES)
    print("FAIL" if failed else "PASS", f"({failed} failing cases)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
