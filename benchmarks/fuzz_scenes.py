"""Hostile-input fuzzing: issue 33's classes at volume (default), and issue 19's scene fields.

    NUMBA_NUM_THREADS=1 nice -n 10 python benchmarks/fuzz_scenes.py [--classes paths nesting
        fields limits fmu signals] [--scale 1] [--seed 33] [--timeout 60] [--budget 3600]
        [--out cases.jsonl] [-v]
    NUMBA_NUM_THREADS=1 python benchmarks/fuzz_scenes.py --classes scene-fields [--scenes ...]

Issue 33 (part 7). Each mutation has an expectation: refused (exit 2, ONE line on stderr that
names what the user typed: the option, the field or the file) or, for signals, stopped
(128 + signal, one line). The CLI mutations run in one long-lived worker process
(``ridge_cli.main.main`` in-process, its own TMPDIR), each in an empty folder; after each,
nothing may have been added anywhere under the fuzzer's folder or in the worker's TMPDIR.

- ``paths``: a folder, a FIFO, a symbolic-link loop, a dangling link, a missing file, a path
  through a file, a name over 255 bytes, /dev/null, ``~nosuchuser/...`` and ``~/missing`` as the
  scene of build/punch/ship/fmu/hull/inspect, as --ridge, as a sweep file, as the scene path
  fields (ship.hull, ship.open_water_curve, ship.propeller.curve), as sweep.base_scene and a
  sweep parameter, in file names with spaces, quotes, unicode, tabs; outputs (-o, --plot) that
  are a folder, a FIFO, a link loop or under a file; scene.name escapes (``..``, separators,
  control characters, Windows-reserved characters, 201 characters; through build --vtk, ship,
  punch and a sweep parameter: nothing may be written anywhere).
- ``nesting``: arrays, inline tables, mixed, dotted keys, table headers and arrays of tables
  33 to 10 000 deep at the top of a scene, in [ridge]/[ship], as a field's value; in sweep
  files ([sweep], [parameters] values and range keys); JSON 33 to 10 000 deep under every
  key of a ridge file's metadata (inspect, ship --ridge). Expected: "nested more than 32 deep"
  naming the file.
- ``fields``: misspelt, case-changed and another section's keys in every section of every
  shipped scene, unknown and other-kind (unused) sections, unknown [sweep] keys, sections and
  parameter paths, a parameter of the other kind's section. Expected: the key named.
- ``limits``: DEM steps (ship.max_time, creation.max_time, a stiff modulus), pieces
  (ridge.length, rubble --n), communication steps (--mode cosim|osp --step, --tolerance),
  tasks (ranges, num, products, zips), --workers / --numba-threads (too many, their product,
  0 and negative): refused within 30 s naming the option (a refusal later than that did work
  first and counts as a hang).
- ``fmu``: the OpenWaterResistance FMU through fmpy and raw ctypes calls in a subprocess:
  get/set of every type with value references of another type, >= 2^31, 2^32 - 1, beyond the
  last one, mixed with valid ones (fmi2Error and nothing written, else silent acceptance);
  NULL arrays; calls on freed, foreign and NULL handles, double frees; doStep with a NaN,
  infinite or negative step; damaged serialized states (garbage, truncated, bit flips,
  spliced: refused, or accepted only when the state's values are unchanged). After each call
  the instance must still answer fmi2OK with finite values.
- ``signals``: SIGINT, SIGTERM and two of them (0-0.5 s apart) at a random time from
  --signal-after (0.5 s: before that the interpreter has not run ``ridge``'s entry point) to
  6-12 s into ``ridge build`` (with and without --checkpoint), ``punch``, ``ship`` and
  ``ship --mode cosim``: exit 130/143, one line, no file but the checkpoint, TMPDIR empty.

Columns: crash (a signal death, rc 134/139, the worker gone), hang (past --timeout, or refused
only after 30 s), traceback (an error that is not one line, an unexpected exit status),
silent acceptance (exit 0, or fmi2OK, where a refusal was due), leftover file, unnamed (refused
without naming what was typed). Exit status 1 if any is non-zero.

Figures (seed 33, scale 1, at dcaa917, 2 shared cores with other runs, nice -n 10, 1 worker):

    | class | mutations | crash | hang | traceback | silent acceptance | leftover file | unnamed |
    |---|---|---|---|---|---|---|---|
    | paths | 912 | 0 | 0 | 0 | 0 | 0 | 0 |
    | nesting | 1 270 | 0 | 0 | 0 | 0 | 0 | 0 |
    | fields | 1 887 | 0 | 0 | 0 | 0 | 0 | 0 |
    | limits | 720 | 0 | 0 | 0 | 0 | 0 | 0 |
    | fmu | 1 500 | 0 | 0 | 0 | 0 | 0 | 0 |
    | signals | 30 | 0 | 0 | 0 | 0 | 0 | 0 |
    | all | 6 319 | 0 | 0 | 0 | 0 | 0 | 0 |

    6 319 mutations in 228 s (signals about 120 s, 30 runs; the CLI classes 4 789 in about
    100 s; the FMU's build and 1 500 calls the rest). The first runs of this fuzzer found the
    defects fixed in d0d4969 (a folder or FIFO as a scene path field, a FIFO or link loop as
    -o, ENAMETOOLONG as exit 1), 26b02d6 (a FIFO or link loop as --plot), d4c40d2 (a signal
    while the parser and numba load: rc -15 or a traceback; a second signal after the
    command's line: rc -15; a compiler killed by the second Ctrl-C left cc*.o in TMPDIR),
    0e5d5e5 (ship.open_water_curve accepted where open_water_resistance is not listed) and
    dcaa917 (an interrupt inside fmpy's extract left the unpacked FMU). ``--classes signals
    --scale 2 --seed 34 --signal-after 0.15`` (60 runs) found a tmpXXXX folder left by two
    SIGINT 0.01 s apart into ``ridge ship --mode cosim`` (a signal between the unpack folder's
    mkdtemp and its record: d040cc3; the FMU build's folders: 697b888) and, once that was gone,
    the same two signals ending in "doStep ... failed with status 4", rc 1 (the second inside
    the ridge FMU's call: 533816a); now 0 failures in 60. Slowest refusal: a dotted key 10 000 parts deep, 3-22 s (tomllib is
    quadratic in a dotted key's parts).

``--classes scene-fields`` (issue 19): for each shipped scene (scenes/*.toml), for every field
the scene's kind accepts
(dem_core.config.scene.SCENE_FIELDS, present in the file or not), each mutation of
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
    def __init__(self, tmpdir: Path | None = None):
        env = dict(os.environ, NUMBA_NUM_THREADS=os.environ.get("NUMBA_NUM_THREADS", "1"))
        if tmpdir is not None:          # the worker's temporary folders, checked after each case
            env["TMPDIR"] = str(tmpdir)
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
    from dem_core.config.scene import parse_scene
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
    import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
    from dem_core.config.scene import SCENE_FIELDS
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
    from dem_core.io.ridgefile import load_ridge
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


# --------------------------------------------------------------------------- field class
def run_fields(args) -> int:
    """The issue-19 class: every scene field of every shipped scene mutated, the CLI run on it."""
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



# =========================================================================== issue 33 classes
# Each case is one mutation with an expectation: "refuse" (exit 2, one line on stderr naming
# ``words``: the option, field or file the user typed) or "clean" (any of exit 0/1/2 with at
# most one error line). Every case runs in an empty folder (and, for the CLI worker, its own
# TMPDIR); after it, nothing may have been added anywhere under the fuzzer's folder.
CLASSES = ("paths", "nesting", "fields", "limits", "fmu", "signals")
COLUMNS = ("crash", "hang", "traceback", "silent", "leftover", "unnamed")
SHIP_SMALL = SCENES / "ship_small.toml"
PUNCH_SMALL = SCENES / "punch_small.toml"
SHIP_RIDGE = SCENES / "ridges" / "ship_small.npz"
REFUSE_WITHIN = 30.0        # s: a refusal later than this did work first (counted as a hang)


class Case:
    __slots__ = ("cls", "label", "argv", "words", "expect", "setup", "timeout")

    def __init__(self, cls, label, argv, words=(), expect="refuse", setup=None, timeout=None):
        self.cls, self.label, self.argv, self.words = cls, label, argv, tuple(words)
        self.expect, self.setup, self.timeout = expect, setup, timeout


def tree(folder: Path) -> set[str]:
    out = set()
    for dirpath, dirnames, filenames in os.walk(folder, followlinks=False):
        for name in dirnames + filenames:
            out.add(os.path.relpath(os.path.join(dirpath, name), folder))
    return out


def judge(case: Case, rc, err: str, wall: float, added: list[str]) -> tuple[str, str]:
    """The case's outcome: "ok" or one of COLUMNS, with a detail."""
    if rc in ("crash", "hang"):
        return rc, err.strip()[-300:]
    if not isinstance(rc, int) or rc < 0 or rc in (134, 139):
        return "crash", f"rc {rc}: {err.strip()[-200:]}"
    lines = [ln for ln in err.splitlines() if ln.strip() and ": warning: " not in ln]
    if "Traceback" in err or (rc != 0 and len(lines) != 1) or rc not in (0, 1, 2):
        return "traceback", f"rc {rc}: " + " | ".join(lines)[-300:]
    if added:
        return "leftover", f"{sorted(added)[:5]} after rc {rc}"
    if case.expect == "refuse":
        if rc == 0:
            return "silent", "accepted (rc 0)"
        if rc != 2:
            return "unnamed", f"rc {rc}, not refused: {lines[0][:200]}"
        # a word may be a tuple of alternatives (a path as typed, or as repr() quotes it)
        missing = [w for w in case.words
                   if not any(alt in lines[0] for alt in (w if isinstance(w, tuple) else (w,)))]
        if missing:
            return "unnamed", f"{missing} not in: {lines[0][:240]}"
        if wall > REFUSE_WITHIN:
            return "hang", f"refused only after {wall:.0f} s: {lines[0][:200]}"
    return "ok", lines[0][:200] if lines else ""


def scene_text(path: Path) -> str:
    return path.read_text()


def scene_data(path: Path) -> dict:
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def with_line(text: str, section: str, line: str) -> str:
    """``text`` with ``line`` added as the first line of ``[section]`` (appended if absent)."""
    out, done = [], False
    for ln in text.splitlines():
        out.append(ln)
        if not done and ln.strip() == f"[{section}]":
            out.append(line)
            done = True
    if not done:
        out += ["", f"[{section}]", line]
    return "\n".join(out) + "\n"


def set_field(text: str, section: str, key: str, value: str) -> str:
    """``text`` with ``key = value`` in ``[section]`` (replacing the key's line there)."""
    out, inside, done = [], False, False
    for ln in text.splitlines():
        stripped = ln.strip()
        if stripped.startswith("["):
            if inside and not done:
                out.append(f"{key} = {value}")
                done = True
            inside = stripped == f"[{section}]"
        elif inside and not done and stripped.split("=")[0].strip() == key:
            out.append(f"{key} = {value}")
            done = True
            continue
        out.append(ln)
    if inside and not done:
        out.append(f"{key} = {value}")
        done = True
    if not done:
        out += ["", f"[{section}]", f"{key} = {value}"]
    return "\n".join(out) + "\n"


def sweep_text(base: Path, kind: str, extra: str = "", sweep_extra: str = "",
               parameters: str = '"scene.seed" = [0]') -> str:
    return (f'[sweep]\nname = "fz"\nbase_scene = {json.dumps(str(base))}\nkind = "{kind}"\n'
            f"{sweep_extra}\n[parameters]\n{parameters}\n{extra}")


# --------------------------------------------------------------------------- paths
ODD_KINDS = ("folder", "fifo", "loop", "dangling", "missing", "through-file", "too-long",
             "device", "nosuchuser", "home-missing", "empty-name-dir")


def make_odd(kind: str, folder: Path, name: str, rng) -> Path:
    """A path of ``kind`` in ``folder`` (created there) that is not a readable regular file."""
    p = folder / name
    if kind == "folder":
        p.mkdir()
    elif kind == "fifo":
        os.mkfifo(p)
    elif kind == "loop":
        os.symlink(p, p)
    elif kind == "dangling":
        os.symlink(folder / f"gone-{name}", p)
    elif kind == "missing":
        pass
    elif kind == "through-file":
        (folder / "plain.txt").write_text("x")
        p = folder / "plain.txt" / name
    elif kind == "too-long":
        p = folder / ("x" * 300 + name)
    elif kind == "device":
        p = Path("/dev/null")
    elif kind == "nosuchuser":
        p = Path(f"~nosuchuser{rng.randrange(10**6)}/{name}")
    elif kind == "home-missing":
        p = Path(f"~/nonexistent-ridge-fuzz-{rng.randrange(10**9)}/{name}")
    elif kind == "empty-name-dir":
        p = folder / "sub"
        p.mkdir()
        p = Path(str(p) + "/")
    return p


def path_cases(rng, n_names: int):
    names = ["s.toml", "with space.toml", "ünï cödé.toml", "q'u\"ote.toml", "x.npz", "r.csv",
             "a;b&c|d.toml", "tab\tname.toml"][:n_names]
    consumers = [
        ("scene of build", lambda p, d: ["build", str(p), "-o", str(d / "r.npz"), "-q"]),
        ("scene of punch", lambda p, d: ["punch", str(p), "-o", str(d / "o.csv"), "-q"]),
        ("scene of ship", lambda p, d: ["ship", str(p), "--max-time", "0.01", "-o",
                                        str(d / "o.csv"), "-q"]),
        ("scene of fmu", lambda p, d: ["fmu", str(p), "-o", str(d / "R.fmu")]),
        ("ship --ridge", lambda p, d: ["ship", str(SHIP_SMALL), "--ridge", str(p),
                                       "--max-time", "0.01", "-o", str(d / "o.csv"), "-q"]),
        ("punch --ridge", lambda p, d: ["punch", str(PUNCH_SMALL), "--ridge", str(p), "-o",
                                        str(d / "o.csv"), "-q"]),
        ("fmu --ridge", lambda p, d: ["fmu", str(SHIP_SMALL), "--ridge", str(p), "-o",
                                      str(d / "R.fmu")]),
        ("inspect ridge", lambda p, d: ["inspect", str(p)]),
        ("inspect --scene", lambda p, d: ["inspect", str(SHIP_RIDGE), "--scene", str(p)]),
        ("sweep file", lambda p, d: ["sweep", str(p), "-o", str(d / "out"), "-q"]),
        ("hull check", lambda p, d: ["hull", str(p), "-o", str(d / "h")]),
    ]
    field_consumers = [("ship.hull", "ship", "hull"),
                       ("ship.open_water_curve", "ship", "open_water_curve"),
                       ("ship.propeller.curve", "ship.propeller", "curve")]
    for kind in ODD_KINDS:
        for name in names:
            for what, argv in consumers:
                def setup(d, kind=kind, name=name, argv=argv, seed=rng.randrange(10**9)):
                    import random
                    p = make_odd(kind, d, name, random.Random(seed))
                    return argv(p, d), [(str(p), repr(str(p))[1:-1])]
                yield Case("paths", f"{kind} as {what} ({name!r})", None, setup=setup)
            for field, section, key in field_consumers:
                def setup(d, kind=kind, name=name, field=field, section=section, key=key,
                          seed=rng.randrange(10**9)):
                    import random
                    p = make_odd(kind, d, name, random.Random(seed))
                    scene = d / "scene.toml"
                    scene.write_text(set_field(scene_text(SHIP_SMALL), section, key,
                                               json.dumps(str(p))))
                    words = [field]
                    if field == "ship.hull" and kind in ("folder", "empty-name-dir"):
                        words = ["hull_parts.txt"]  # a folder is a hull's form: its parts file
                    return (["ship", str(scene), "--max-time", "0.01", "-o",
                             str(d / "o.csv"), "-q"], words)
                yield Case("paths", f"{kind} as {field} ({name!r})", None, setup=setup)
            for what in ("sweep.base_scene", "sweep parameter"):
                def setup(d, kind=kind, name=name, what=what, seed=rng.randrange(10**9)):
                    import random
                    p = make_odd(kind, d, name, random.Random(seed))
                    sweep = d / "sweep.toml"
                    if what == "sweep.base_scene":
                        sweep.write_text(sweep_text(p, "punch"))
                        words = ["sweep.base_scene"]
                    else:
                        sweep.write_text(sweep_text(
                            SHIP_SMALL, "ship",
                            parameters=f'"ship.open_water_curve" = [{json.dumps(str(p))}]'))
                        words = ["ship.open_water_curve"]
                    if kind == "too-long":      # the OS refuses the name: the path is named
                        words = [(words[0], repr(str(p))[1:-1])]
                    return ["sweep", str(sweep), "-o", str(d / "out"), "-q"], words
                yield Case("paths", f"{kind} as {what} ({name!r})", None, setup=setup)
    # outputs that are not files: refused before the run, the odd thing left as it was
    outputs = [
        ("ship -o", lambda d, o: ["ship", str(SHIP_SMALL), "--max-time", "0.01", "-o", str(o),
                                  "-q"], "o.csv", "-o/--output"),
        ("build -o", lambda d, o: ["build", str(PUNCH_SMALL), "-o", str(o), "-q"], "r.npz",
         "-o/--output"),
        ("inspect --plot", lambda d, o: ["inspect", str(SHIP_RIDGE), "--plot", str(o)],
         "p.png", "--plot"),
    ]
    for kind in ("folder", "fifo", "through-file", "loop"):
        for what, argv, name, option in outputs:
            def setup(d, kind=kind, argv=argv, name=name, option=option):
                import random
                p = make_odd(kind, d, name, random.Random(0))
                return argv(d, p), [option]
            yield Case("paths", f"{kind} as {what}", None, setup=setup, timeout=120)
    # scene.name escapes
    # TOML basic-string fragments (escapes decoded as JSON decodes them)
    pieces = ["..", ".", "/", "\\\\", "a", "ESC", "-", ":", "\\u0001", "\\t", "\\n", "~",
              "\\u007f", "*", "?", "<", ">", "|", '\\"', " "]
    bad = set()
    while len(bad) < 6 * n_names + 20:
        name = "".join(rng.choice(pieces) for _ in range(rng.randint(1, 5)))
        probe = json.loads(f'"{name}"')
        if (any(c in probe for c in '/\\:*?<>|"') or probe in (".", "..")
                or probe.startswith((".", "-")) or any(ord(c) < 32 or ord(c) == 127
                                                       for c in probe)):
            bad.add(name)
    bad |= {"x" * 201, "/etc/passwd", "../../ESCAPED", "a/../../b", "\\u0000x"}
    for name in sorted(bad):
        for what in ("build --vtk", "ship", "punch", "sweep"):
            def setup(d, name=name, what=what):
                work = d / "a" / "b"
                work.mkdir(parents=True)
                value = f'"{name}"'
                src = SHIP_SMALL if what == "ship" else PUNCH_SMALL
                scene = work / "s.toml"
                scene.write_text(set_field(scene_text(src), "scene", "name", value))
                if what == "build --vtk":
                    return ["build", str(scene), "-o", str(work / "r.npz"), "--vtk",
                            str(work / "vtk"), "-q"], ["scene.name"]
                if what == "ship":
                    return ["ship", str(scene), "--max-time", "0.01", "-o",
                            str(work / "o.csv"), "-q"], ["scene.name"]
                if what == "punch":
                    return ["punch", str(scene), "-o", str(work / "o.csv"), "-q"], ["scene.name"]
                sweep = work / "sw.toml"
                sweep.write_text(sweep_text(PUNCH_SMALL, "punch",
                                            parameters=f'"scene.name" = [{value}]'))
                return ["sweep", str(sweep), "-o", str(work / "out"), "-q"], ["scene.name"]
            yield Case("paths", f"scene.name = {name} via {what}", None, setup=setup)


# --------------------------------------------------------------------------- nesting
def nested(form: str, depth: int) -> str:
    """A TOML value (or, for 'dotted'/'header', whole lines) nested ``depth`` deep."""
    if form == "array":
        return "[" * depth + "1" + "]" * depth
    if form == "inline":
        return "{a = " * depth + "1" + "}" * depth
    if form == "mixed":
        return "".join("[" if i % 2 == 0 else "{a = " for i in range(depth)) + "1" + "".join(
            "]" if i % 2 == 0 else "}" for i in reversed(range(depth)))
    if form == "array-of-arrays":
        return "[" * depth + "1, 2" + "], [3]" * 0 + "]" * depth
    raise ValueError(form)


NEST_FORMS = ("array", "inline", "mixed", "array-of-arrays", "dotted", "header", "aot")


def deep_lines(form: str, depth: int, key: str = "deep") -> str:
    if form == "dotted":
        return ".".join([key] * depth) + " = 1"
    if form == "header":
        return "[" + ".".join([key] * depth) + "]\nv = 1"
    if form == "aot":
        return "[[" + ".".join([key] * depth) + "]]\nv = 1"
    return f"{key} = {nested(form, depth)}"


def crafted_ridge(folder: Path, change) -> Path:
    """scenes/ridges/ship_small.npz with its metadata changed by ``change(dict) -> str|dict``
    and the checksum recomputed (a crafted file, not a damaged one)."""
    import numpy as np
    from dem_core.io.ridgefile import _checksum
    with np.load(SHIP_RIDGE, allow_pickle=False) as npz:
        entries = {k: npz[k] for k in npz.files}
    meta = change(json.loads(str(entries["metadata"])))
    entries["metadata"] = np.array(meta if isinstance(meta, str) else json.dumps(meta))
    entries["checksum"] = np.array(_checksum({k: v for k, v in entries.items()
                                              if k != "checksum"}))
    path = folder / "crafted.npz"
    with open(path, "wb") as fh:
        np.savez(fh, **entries)
    return path


def nesting_cases(rng, depths):
    for depth in depths:
        for form in NEST_FORMS:
            table_form = form in ("dotted", "header", "aot")
            # scenes: at the top, as an unknown key of a section, as a known field's value
            places = [("top", None), ("[ridge]", "ridge"), ("[ship]", "ship")]
            if not table_form:
                places += [("ridge.seed", "ridge.seed"), ("ship.effects", "ship.effects"),
                           ("scene.name", "scene.name")]
            for place, where in places:
                for cmd in ("build", "ship"):
                    def setup(d, form=form, depth=depth, where=where, cmd=cmd):
                        text = scene_text(SHIP_SMALL)
                        if where is None:
                            text = deep_lines(form, depth) + "\n" + text
                        elif "." in where:
                            section, key = where.rsplit(".", 1)
                            if section == "ridge" and key == "seed":
                                section = "scene"
                            text = set_field(text, section, key, nested(form, depth))
                        elif table_form:
                            text = text + "\n" + deep_lines(form, depth, where) + "\n"
                        else:
                            text = with_line(text, where, deep_lines(form, depth))
                        scene = d / "deep scene.toml"
                        scene.write_text(text)
                        out = "r.npz" if cmd == "build" else "o.csv"
                        return [cmd, str(scene), "-o", str(d / out), "-q"], \
                            ["deep scene.toml", "nested more than 32 deep"]
                    yield Case("nesting", f"scene {place} {form} x{depth} ({cmd})", None,
                               setup=setup)
            # sweep files
            for place in ("top", "[sweep]", "[parameters] value", "[parameters] range key"):
                if table_form and place != "top":
                    continue
                def setup(d, form=form, depth=depth, place=place):
                    if place == "top":
                        text = deep_lines(form, depth) + "\n" + sweep_text(PUNCH_SMALL, "punch")
                    elif place == "[sweep]":
                        text = sweep_text(PUNCH_SMALL, "punch", sweep_extra=deep_lines(form,
                                                                                         depth))
                    elif place == "[parameters] value":
                        text = sweep_text(PUNCH_SMALL, "punch",
                                          parameters=f'"scene.seed" = {nested(form, depth)}')
                    else:
                        text = sweep_text(PUNCH_SMALL, "punch",
                                          parameters=f'"scene.seed" = {{ start = '
                                                     f'{nested(form, depth)}, stop = 2 }}')
                    sweep = d / "deep sweep.toml"
                    sweep.write_text(text)
                    return ["sweep", str(sweep), "-o", str(d / "out"), "-q"], \
                        ["deep sweep.toml", "nested more than 32 deep"]
                yield Case("nesting", f"sweep {place} {form} x{depth}", None, setup=setup)
        # ridge metadata (JSON): deep under a new key and under each known one
        json_forms = {"array": lambda n: "[" * n + "]" * n,
                      "object": lambda n: '{"a": ' * n + "1" + "}" * n,
                      "mixed": lambda n: "".join('[{"a": ' for _ in range(n // 2))
                      + "1" + "".join("}]" for _ in range(n // 2))}
        for jform, make in json_forms.items():
            for key in ("x", "scene_settings", "creation", "profile", "seed", "scene", "study"):
                for cmd in ("inspect", "ship"):
                    def setup(d, make=make, key=key, depth=depth, cmd=cmd):
                        def change(meta):
                            text = json.dumps({k: v for k, v in meta.items() if k != key})
                            return text[:-1] + f', "{key}": ' + make(depth) + "}"
                        ridge = crafted_ridge(d, change)
                        argv = (["inspect", str(ridge)] if cmd == "inspect" else
                                ["ship", str(SHIP_SMALL), "--ridge", str(ridge), "--max-time",
                                 "0.01", "-o", str(d / "o.csv"), "-q"])
                        return argv, ["crafted.npz", "nested more than 32 deep"]
                    yield Case("nesting", f"ridge metadata {key} {jform} x{depth} ({cmd})",
                               None, setup=setup)


# --------------------------------------------------------------------------- unknown fields
def typos(word: str, rng, n: int) -> set[str]:
    out = set()
    letters = "abcdefghijklmnopqrstuvwxyz_"
    tries = 0
    while len(out) < n and tries < 50 * n:
        tries += 1
        w = list(word)
        op = rng.randrange(5)
        i = rng.randrange(len(w))
        if op == 0 and len(w) > 1:
            j = min(i + 1, len(w) - 1)
            w[i], w[j] = w[j], w[i]
        elif op == 1:
            w.insert(i, rng.choice(letters))
        elif op == 2 and len(w) > 1:
            del w[i]
        elif op == 3:
            w[i] = rng.choice(letters)
        else:
            w = list(word.upper() if rng.random() < 0.5 else word.capitalize())
        t = "".join(w)
        if t != word:
            out.add(t)
    return out


def field_cases(rng, n_typos: int):
    import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
    from dem_core.config.scene import SCENE_FIELDS
    known = {}
    for spec in SCENE_FIELDS:
        known.setdefault(spec.section, set()).add(spec.name)
    all_names = {spec.name for spec in SCENE_FIELDS}
    for scene_path in sorted(SCENES.glob("*.toml")):
        data = scene_data(scene_path)
        kind = data["scene"]["kind"]
        sections = [s for s in data if s != "ship"] + (["ship", "ship.propeller"]
                                                       if "ship" in data else [])
        cmd = "build"
        for section in sections:
            names = sorted(known.get(section, ()))
            keys = set()
            for name in rng.sample(names, min(len(names), 6)):
                keys |= typos(name, rng, n_typos)
            others = sorted(all_names - set(names))
            keys |= set(rng.sample(others, min(len(others), 4)))       # another section's field
            keys |= {"zz_unknown", "unused", f"x{rng.randrange(10**6)}"}
            for key in sorted(keys):
                for value in ("1.0", '"text"'):
                    def setup(d, scene_path=scene_path, section=section, key=key, value=value):
                        scene = d / "scene.toml"
                        scene.write_text(with_line(scene_text(scene_path), section,
                                                   f'"{key}" = {value}'))
                        return ["build", str(scene), "-o", str(d / "r.npz"), "-q"], [key]
                    yield Case("fields", f"{scene_path.stem} [{section}] {key} = {value}", None,
                               setup=setup)
        # sections: unknown, misspelt, of the other kind (unused by this scene)
        extra = {"ridges", "Ship", "RIDGE", "scene2", "creaton", "outputs", "water.extra",
                 "ridge.sub", "ship.propeler", "ship.propeller.blade"}
        extra |= {"punch"} if kind == "ship" else {"ship", "ship.propeller"}
        for section in sorted(extra):
            def setup(d, scene_path=scene_path, section=section, kind=kind):
                scene = d / "scene.toml"
                scene.write_text(scene_text(scene_path) + f"\n[{section}]\nmax_time = 1.0\n")
                if kind == "punch" and section.startswith("ship"):
                    named = "[ship]"     # a sub-table of [ship]: [ship] is unused in a punch
                elif section.startswith("ship.propeller."):
                    named = section.split(".")[-1]
                else:
                    named = section
                return ["build", str(scene), "-o", str(d / "r.npz"), "-q"], [named]
            yield Case("fields", f"{scene_path.stem} section [{section}]", None, setup=setup)
    # a field that cannot act: an open-water curve where scene.effects lacks its effect
    for scene_path in (SHIP_SMALL, SCENES / "ship_ridge.toml"):
        for name in ("c.csv", "open water.csv", "ü.csv", "curve.txt"):
            def setup(d, scene_path=scene_path, name=name):
                curve = d / name
                curve.write_text("speed,resistance\n0,0\n1,10\n2,40\n")
                scene = d / "scene.toml"
                scene.write_text(set_field(scene_text(scene_path), "ship", "open_water_curve",
                                           json.dumps(str(curve))))
                return ["ship", str(scene), "--max-time", "0.01", "-o", str(d / "o.csv"),
                        "-q"], ["ship.open_water_curve", "open_water_resistance"]
            yield Case("fields", f"{scene_path.stem} unused ship.open_water_curve ({name})",
                       None, setup=setup)
    # sweep files: [sweep] keys, sections, parameter paths
    for key in sorted(typos("base_scene", rng, n_typos) | typos("outputs", rng, n_typos)
                      | {"worker", "zz"}):
        def setup(d, key=key):
            sweep = d / "s.toml"
            sweep.write_text(sweep_text(PUNCH_SMALL, "punch", sweep_extra=f'"{key}" = 1'))
            return ["sweep", str(sweep), "-o", str(d / "out"), "-q"], [key]
        yield Case("fields", f"sweep [sweep] {key}", None, setup=setup)
    for section in ("parameter", "Parameters", "zip", "sweeps", "scene"):
        def setup(d, section=section):
            sweep = d / "s.toml"
            sweep.write_text(sweep_text(PUNCH_SMALL, "punch", extra=f"[{section}]\na = 1\n"))
            return ["sweep", str(sweep), "-o", str(d / "out"), "-q"], [section]
        yield Case("fields", f"sweep section [{section}]", None, setup=setup)
    paths = [spec.path for spec in SCENE_FIELDS]
    for path in rng.sample(paths, min(len(paths), 30)):
        section, name = path.rsplit(".", 1)
        for bad in sorted(typos(name, rng, 2)) + ["nosuch"]:
            for kind, base in (("punch", PUNCH_SMALL), ("ship", SHIP_SMALL)):
                def setup(d, section=section, bad=bad, kind=kind, base=base):
                    sweep = d / "s.toml"
                    sweep.write_text(sweep_text(base, kind,
                                                parameters=f'"{section}.{bad}" = [1.0]'))
                    return ["sweep", str(sweep), "-o", str(d / "out"), "-q"], \
                        [f"{section}.{bad}"]
                yield Case("fields", f"sweep parameter {section}.{bad} ({kind})", None,
                           setup=setup)
    # a field of the other kind's section in a sweep (unused by that kind)
    for path in ("punch.speed", "ship.max_time", "ship.propeller.curve", "punch.diameter"):
        for kind, base in (("punch", PUNCH_SMALL), ("ship", SHIP_SMALL)):
            if path.split(".")[0] == kind:
                continue
            def setup(d, path=path, kind=kind, base=base):
                sweep = d / "s.toml"
                sweep.write_text(sweep_text(base, kind, parameters=f'"{path}" = [1.0]'))
                # the base scene with that section: the section named as unused by the kind
                return ["sweep", str(sweep), "-o", str(d / "out"), "-q"], \
                    [f"[{path.split('.')[0]}]", "not used by scene.kind"]
            yield Case("fields", f"sweep parameter {path} in a {kind} sweep", None, setup=setup)


# --------------------------------------------------------------------------- limits
def limit_cases(rng, n: int):
    big = lambda lo, hi: 10 ** rng.uniform(math.log10(lo), math.log10(hi))   # noqa: E731
    for i in range(n):
        # DEM steps: a ship scene's max_time, a punch's, a creation's at a stiff modulus
        t = big(2e4, 1e6)
        def setup(d, t=t):
            scene = d / "s.toml"
            scene.write_text(set_field(scene_text(SHIP_SMALL), "ship", "max_time", repr(t)))
            return ["ship", str(scene), "-o", str(d / "o.csv"), "-q"], \
                ["limit 100,000,000", "--allow-large"]
        yield Case("limits", f"ship.max_time = {t:.3g}", None, setup=setup)
        t = big(2e4, 1e6)
        def setup(d, t=t):
            scene = d / "s.toml"
            scene.write_text(set_field(scene_text(PUNCH_SMALL), "creation", "max_time", repr(t)))
            return ["build", str(scene), "-o", str(d / "r.npz"), "-q"], \
                ["limit 100,000,000", "--allow-large"]
        yield Case("limits", f"creation.max_time = {t:.3g}", None, setup=setup)
        t = big(2e4, 1e6)
        def setup(d, t=t):
            scene = d / "s.toml"
            scene.write_text(set_field(scene_text(PUNCH_SMALL), "punch", "max_time", repr(t)))
            return ["punch", str(scene), "--ridge", str(d / "none.npz"), "-o",
                    str(d / "o.csv"), "-q"], ["none.npz"]
        # (a punch needs its ridge first: the missing --ridge is refused before the steps)
        yield Case("limits", f"punch.max_time = {t:.3g} (no ridge)", None, setup=setup)
        e = big(1e11, 1e12)
        def setup(d, e=e):
            scene = d / "s.toml"
            text = set_field(scene_text(PUNCH_SMALL), "ridge", "young_modulus", repr(e))
            scene.write_text(set_field(text, "creation", "max_time", "1e5"))
            return ["build", str(scene), "-o", str(d / "r.npz"), "-q"], \
                ["limit 100,000,000", "--allow-large"]
        yield Case("limits", f"ridge.young_modulus = {e:.3g}, creation 1e5 s", None,
                   setup=setup)
        # pieces
        length = big(3e3, 1e6)
        def setup(d, length=length):
            scene = d / "s.toml"
            scene.write_text(set_field(scene_text(PUNCH_SMALL), "ridge", "length", repr(length)))
            # beyond 1e4 m the field's range refuses it first, naming the field
            return ["build", str(scene), "-o", str(d / "r.npz"), "-q"], \
                [("pieces", "ridge.length: "), ("--allow-large", "out of range")]
        yield Case("limits", f"ridge.length = {length:.3g}", None, setup=setup)
        count = int(big(1.1e6, 1e12))
        yield Case("limits", f"rubble --n {count}", ["rubble", "--n", str(count), "-o",
                                                    "@DIR@/r.png"], ["--n", "--allow-large"])
        # communication steps
        h = big(1e-13, 5e-8)     # ship_small: 6 s simulated, > 1.2e8 steps
        mode = rng.choice(["cosim", "osp"])
        argv = ["ship", str(SHIP_SMALL), "--mode", mode, "--step", repr(h), "-o", "@DIR@/o.csv",
                "-q"]
        if mode == "cosim" and rng.random() < 0.3:
            argv += ["--tolerance", "1e-3"]
        yield Case("limits", f"--mode {mode} --step {h:.3g}", argv, ["--step", "--allow-large"])
        # tasks
        form = rng.choice(["range", "num", "product", "zip"])
        m = int(big(10_001, 1e9))
        if form == "range":
            params = f'"scene.seed" = {{ start = 0, stop = {m - 1} }}'
        elif form == "num":
            params = f'"ridge.void_fraction" = {{ start = 0.3, stop = 0.6, num = {m} }}'
        elif form == "product":
            k = int(math.isqrt(m)) + 1
            params = (f'"scene.seed" = {{ start = 0, stop = {k - 1} }}\n'
                      f'"punch.speed" = {{ start = 0.01, stop = 0.05, num = {k} }}')
        else:
            params = (f'"scene.seed" = {{ start = 0, stop = {m - 1} }}\n'
                      f'"ridge.length" = {{ start = 2.0, stop = 3.0, num = {m} }}\n'
                      f'"punch.speed" = [0.01, 0.02]')
        def setup(d, params=params):
            sweep = d / "s.toml"
            sweep.write_text(sweep_text(PUNCH_SMALL, "punch", parameters=params))
            # above 100 000 (one parameter's values, or the plan) a hard limit refuses first,
            # naming it (53cca0a: "N tasks, more than one sweep holds (100,000, a hard limit
            # that --allow-large does not lift)")
            return ["sweep", str(sweep), "-o", str(d / "out"), "-q"], \
                [("limit 10,000 tasks", "values > 100000", "tasks > 100000", "num ",
                  "more than one sweep holds"),
                 ("--allow-large", "> 100000")]
        yield Case("limits", f"sweep of {m} tasks ({form})", None, setup=setup)
        # workers and threads (limit 4 x cores), and nonsense counts
        from dem_core.engine.limits import MAX_WORKERS_PER_CORE, machine_cores
        limit = MAX_WORKERS_PER_CORE * machine_cores()
        choice = rng.randrange(5)
        if choice == 0:
            opts, word = ["--workers", str(int(big(limit + 1, 2**62)))], "--workers"
        elif choice == 1:
            opts, word = ["--numba-threads", str(int(big(limit + 1, 2**62)))], "--numba-threads"
        elif choice == 2:
            w = rng.randint(2, limit)
            t = rng.randint(limit // w + 1, limit)
            opts, word = ["--workers", str(w), "--numba-threads", str(t)], "--numba-threads"
        elif choice == 3:
            opts, word = ["--workers", str(rng.randint(-10**9, 0))], "--workers"
        else:
            opts, word = ["--numba-threads", str(rng.randint(-10**9, 0))], "--numba-threads"
        def setup(d, opts=opts, word=word):
            sweep = d / "s.toml"
            sweep.write_text(sweep_text(PUNCH_SMALL, "punch"))
            return ["sweep", str(sweep), "-o", str(d / "out"), "-q", *opts], [word]
        yield Case("limits", f"sweep {' '.join(opts)}", None, setup=setup)


# --------------------------------------------------------------------------- the CLI classes
def run_cli_classes(cases, args, work: Path, table: dict, records: list, deadline: float):
    """Run ``cases`` through a long-lived CLI worker; count each into ``table[cls]``."""
    tmp = work / "worker-tmp"
    tmp.mkdir(exist_ok=True)
    worker = Worker(tmp)
    cases_dir = work / "cases"
    cases_dir.mkdir(exist_ok=True)
    stopped = False
    try:
        for case in cases:
            if time.time() > deadline:
                stopped = True
                break
            d = cases_dir / "c"
            d.mkdir()
            argv, words = case.argv, case.words
            try:
                if case.setup is not None:
                    argv, words = case.setup(d)
                    case.words = tuple(words)
                argv = [a.replace("@DIR@", str(d)) for a in argv]
            except (OSError, ValueError) as exc:      # the platform cannot make this case
                shutil.rmtree(d, ignore_errors=True)
                table[case.cls].setdefault("skipped", 0)
                table[case.cls]["skipped"] += 1
                continue
            before_cases, before_tmp = tree(cases_dir), tree(tmp)
            t0 = time.perf_counter()
            result = worker.run(argv, case.timeout or args.timeout)
            wall = time.perf_counter() - t0
            if not worker.alive():
                worker = Worker(tmp)
            added = sorted((tree(cases_dir) - before_cases) | {
                f"TMPDIR/{p}" for p in tree(tmp) - before_tmp})
            outcome, detail = judge(case, result["rc"], result["stderr"], wall, added)
            count(table, records, case, outcome, detail, wall, args)
            _clear(d)
            for p in tmp.iterdir():
                _clear(p)
    finally:
        worker.close()
    return stopped


def _clear(path: Path):
    if path.is_symlink() or not path.is_dir():
        path.unlink(missing_ok=True)
    else:
        shutil.rmtree(path, ignore_errors=True)


def count(table, records, case, outcome, detail, wall, args):
    row = table.setdefault(case.cls, Counter())
    row["mutations"] += 1
    row[outcome] += 1
    if outcome != "ok":
        row.setdefault("examples", [])
        ex = table.setdefault("_examples", {}).setdefault(case.cls, [])
        if len(ex) < 6:
            ex.append(f"{outcome}: {case.label}: {detail[:300]}")
    record = dict(cls=case.cls, case=case.label, outcome=outcome, detail=detail[:500],
                  wall_s=round(wall, 3))
    records.append(record)
    if args.verbose or (outcome != "ok" and not args.quiet_failures):
        print(json.dumps(record), flush=True)


# --------------------------------------------------------------------------- FMU calls
FMU_SCRIPT = r"""
import ctypes, json, math, random, shutil, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, seed, start, stop = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
md = read_model_description(path)
unzipped = extract(path)
TYPES = ("Real", "Integer", "Boolean", "String")
vrs = {t: [v.valueReference for v in md.modelVariables if v.type == t] for t in TYPES}
inputs = [v.valueReference for v in md.modelVariables if v.type == "Real"
          and v.causality == "input"]
allvr = sorted(v.valueReference for v in md.modelVariables)
CT = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int,
      "String": ctypes.c_char_p}
OK, ERROR = 0, 3
def new():
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, instanceName="fuzz",
                  modelIdentifier=md.coSimulation.modelIdentifier)
    s.instantiate(loggingOn=False)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s
main = new()
lib = ctypes.CDLL(main.dll._name)   # its own function objects: fmpy's keep their argtypes
for name in ("GetReal", "GetInteger", "GetBoolean", "GetString", "SetReal", "SetInteger",
             "SetBoolean", "SetString", "DoStep", "GetFMUstate", "SetFMUstate", "FreeFMUstate",
             "SerializedFMUstateSize", "SerializeFMUstate", "DeSerializeFMUstate", "Reset",
             "Terminate"):
    f = getattr(lib, "fmi2" + name)
    f.restype = ctypes.c_int
    f.argtypes = None
lib.fmi2FreeInstance.restype = None
lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
P = ctypes.c_void_p
def call(name, comp, *args):
    return getattr(lib, "fmi2" + name)(P(comp), *args)
def getv(t, refs, comp=None):
    arr = (ctypes.c_uint * len(refs))(*refs)
    out = (CT[t] * len(refs))()
    st = call("Get" + t, comp or main.component, arr, ctypes.c_size_t(len(refs)), out)
    return st, list(out)
def snapshot():
    st, vals = getv("Real", vrs["Real"])
    return st, [repr(v) for v in vals]
def state_bytes():
    state = P()
    assert call("GetFMUstate", main.component, ctypes.byref(state)) == OK
    size = ctypes.c_size_t()
    assert call("SerializedFMUstateSize", main.component, state, ctypes.byref(size)) == OK
    buf = (ctypes.c_char * size.value)()
    assert call("SerializeFMUstate", main.component, state, buf, size) == OK
    call("FreeFMUstate", main.component, ctypes.byref(state))
    return bytes(buf)
def report(i, outcome, detail=""):
    sys.stdout.write("FUZZ " + json.dumps({"i": i, "outcome": outcome, "detail": detail}) + "\n")
    sys.stdout.flush()
def ref(rng, t, valid):
    if valid:
        return rng.choice(vrs[t])
    others = [v for v in allvr if v not in vrs[t]]
    pick = rng.randrange(4)
    if pick == 0 and others:
        return rng.choice(others)
    if pick == 1:
        return rng.choice([2**31, 2**31 - 1 if 2**31 - 1 not in allvr else 2**31 + 1,
                           2**32 - 1, 2**32 - 2])
    if pick == 2:
        return rng.randrange(max(allvr) + 1, 2**32)
    return 2**31 + rng.choice(allvr) if rng.random() < 0.5 else 2**32 - 1 - rng.choice(allvr)
good_state = None
t_now = [0.0]
try:
    for i in range(start, stop):
        rng = random.Random(seed * 1_000_003 + i)
        op = rng.randrange(9)
        if good_state is None:
            main.setReal(inputs[:1], [0.5]) if inputs else None
            good_state, good_snap = state_bytes(), snapshot()
        if op in (0, 1):                       # get with a mix of references
            t = rng.choice([x for x in TYPES if vrs[x]] + ["Integer", "Boolean"])
            n = rng.randint(1, 5)
            valid = [rng.random() < 0.4 or not vrs[t] and False for _ in range(n)]
            valid = [v and bool(vrs[t]) for v in valid]
            refs = [ref(rng, t, v) for v in valid]
            st, vals = getv(t, refs)
            want_ok = all(valid)
            if st == OK and not want_ok:
                report(i, "silent", f"fmi2Get{t}({refs}) -> fmi2OK")
            elif want_ok and st != OK:
                report(i, "unnamed", f"fmi2Get{t}({refs}) of valid references -> {st}")
            elif want_ok and t == "Real" and not all(math.isfinite(v) for v in vals):
                report(i, "silent", f"fmi2GetReal({refs}) -> {vals}")
            else:
                report(i, "ok")
        elif op in (2, 3):                     # set with a mix: nothing written unless all valid
            t = "Real"
            n = rng.randint(1, 4)
            valid = [rng.random() < 0.5 and bool(inputs) for _ in range(n)]
            refs = [rng.choice(inputs) if v else ref(rng, t, False) for v in valid]
            before = getv("Real", inputs)[1] if inputs else []
            vals = [rng.uniform(-2, 2) for _ in refs]
            st = call("SetReal", main.component, (ctypes.c_uint * n)(*refs), ctypes.c_size_t(n),
                      (ctypes.c_double * n)(*vals))
            after = getv("Real", inputs)[1] if inputs else []
            if all(valid):
                report(i, "ok" if st == OK else "unnamed", f"valid set -> {st}")
            elif st == OK:
                report(i, "silent", f"fmi2SetReal({refs}) -> fmi2OK")
            elif before != after:
                report(i, "silent", f"refused fmi2SetReal({refs}) wrote {before} -> {after}")
            else:
                report(i, "ok")
        elif op == 4:                          # NULL arrays with nvr > 0
            t = rng.choice(TYPES)
            n = rng.randint(1, 3)
            which = rng.randrange(3)
            refs = None if which in (0, 2) else (ctypes.c_uint * n)(*vrs["Real"][:1] * n)
            out = None if which in (1, 2) else (CT[t] * n)()
            name = rng.choice(["Get", "Set"]) + t
            st = call(name, main.component, refs, ctypes.c_size_t(n), out)
            report(i, "ok" if st != OK else "silent", f"fmi2{name}(NULL ...) -> {st}")
        elif op == 5:                          # a freed, foreign or NULL handle
            kind = rng.randrange(3)
            if kind == 0:
                other = new()
                handle = other.component
                lib.fmi2FreeInstance(handle)
            elif kind == 1:
                handle = rng.choice([1, 8, 0xDEADBEEF, rng.randrange(2**16, 2**47)])
            else:
                handle = None
            what = rng.choice(["GetReal", "SetReal", "DoStep", "GetFMUstate", "FreeInstance",
                               "Reset", "Terminate"])
            if what == "FreeInstance":
                lib.fmi2FreeInstance(handle)
                st = ERROR
            elif what == "DoStep":
                st = call("DoStep", handle, ctypes.c_double(0.0), ctypes.c_double(0.01), 1)
            elif what == "GetFMUstate":
                state = P()
                st = call("GetFMUstate", handle, ctypes.byref(state))
            elif what in ("Reset", "Terminate"):
                st = call(what, handle)
            else:
                refs = (ctypes.c_uint * 1)(vrs["Real"][0])
                out = (ctypes.c_double * 1)(1.0)
                st = call(what, handle, refs, ctypes.c_size_t(1), out)
            report(i, "ok" if st != OK else "silent", f"{what} on handle {handle} -> {st}")
        elif op == 6:                          # a bad communication step on a fresh instance
            other = new()
            h = rng.choice([math.nan, math.inf, -math.inf, -1.0, -1e-300])
            st = call("DoStep", other.component, ctypes.c_double(0.0), ctypes.c_double(h), 1)
            lib.fmi2FreeInstance(other.component)
            report(i, "ok" if st != OK else "silent", f"doStep(h = {h}) -> {st}")
        else:                                  # damaged serialized states
            form = rng.randrange(4)
            blob = bytearray(good_state)
            if form == 0:
                blob = bytearray(rng.randbytes(rng.randint(0, 4096)))
            elif form == 1:
                blob = blob[:rng.randrange(len(blob))]
            elif form == 2:
                for _ in range(rng.randint(1, 8)):
                    k = rng.randrange(len(blob))
                    blob[k] ^= 1 << rng.randrange(8)
            else:
                blob = blob[:rng.randrange(len(blob))] + bytearray(rng.randbytes(64))
            state = P()
            buf = (ctypes.c_char * max(1, len(blob))).from_buffer_copy(bytes(blob) or b"\0")
            st = call("DeSerializeFMUstate", main.component, buf, ctypes.c_size_t(len(blob)),
                      ctypes.byref(state))
            if st != OK:
                report(i, "ok")
                continue
            mark = snapshot()
            st2 = call("SetFMUstate", main.component, state)
            now = snapshot()
            call("FreeFMUstate", main.component, ctypes.byref(state))
            if st2 != OK:
                report(i, "ok")
            elif now != good_snap:
                report(i, "silent", f"damaged state ({['garbage', 'truncated', 'flipped', 'spliced'][form]}, {len(blob)} bytes) accepted, values {now[1][:3]} vs {good_snap[1][:3]}")
            else:
                report(i, "ok", "a harmless change (same values)")
            # back to the good state for the next mutation
            state = P()
            gb = (ctypes.c_char * len(good_state)).from_buffer_copy(good_state)
            call("DeSerializeFMUstate", main.component, gb, ctypes.c_size_t(len(good_state)),
                 ctypes.byref(state))
            call("SetFMUstate", main.component, state)
            call("FreeFMUstate", main.component, ctypes.byref(state))
        # the instance goes on: a valid get answers fmi2OK with finite values
        st, vals = getv("Real", vrs["Real"])
        if st != OK or not all(math.isfinite(v) for v in vals):
            report(i, "silent", f"instance failed after op {op}: {st} {vals[:3]}")
            main = new()
finally:
    shutil.rmtree(unzipped, ignore_errors=True)
"""


def run_fmu_class(n: int, args, work: Path, table: dict, records: list, deadline: float):
    from models.fmu_build import build_fmu
    tmp = work / "fmu-tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))
    fmu = build_fmu("models.open_water:OpenWaterResistance", work / "fmu")
    i = 0
    while i < n and time.time() < deadline:
        # the shim logs every refusal on stderr: to a file, or a full pipe blocks the script
        log = open(work / "fmu-stderr.txt", "w+")
        proc = subprocess.Popen([sys.executable, "-c", FMU_SCRIPT, str(fmu), str(args.seed),
                                 str(i), str(n)], stdout=subprocess.PIPE,
                                stderr=log, text=True, cwd=work, env=env)
        while i < n:
            ready, _, _ = select.select([proc.stdout], [], [], args.timeout)
            if not ready:
                proc.kill()
                proc.wait()
                count(table, records, Case("fmu", f"FMU call {i}", None), "hang", "", 0, args)
                i += 1
                break
            line = proc.stdout.readline()
            if not line:
                rc = proc.wait()
                if i < n:
                    log.seek(0)
                    err = log.read()[-300:]
                    count(table, records, Case("fmu", f"FMU call {i}", None), "crash",
                          f"rc {rc}: {err}", 0, args)
                    i += 1
                break
            if not line.startswith("FUZZ "):
                continue
            r = json.loads(line[5:])
            if r["i"] != i:          # a second report for one call: keep the first
                continue
            count(table, records, Case("fmu", f"FMU call {i}", None), r["outcome"],
                  r["detail"], 0, args)
            i += 1
        if proc.poll() is None:
            proc.stdout.close()
            proc.wait(timeout=60)
        log.close()
    left = sorted(tree(tmp))
    if left:
        count(table, records, Case("fmu", "FMU temporaries", None), "leftover", str(left[:5]),
              0, args)
        table["fmu"]["mutations"] -= 1


# --------------------------------------------------------------------------- signals
def run_signal_class(n: int, args, work: Path, table: dict, records: list, deadline: float):
    import random
    import signal
    rng = random.Random(args.seed + 7)
    slow_punch = work / "slow_punch.toml"
    slow_punch.write_text(scene_text(PUNCH_SMALL).replace("max_time = 0.6", "max_time = 30.0"))
    assert "max_time = 30.0" in slow_punch.read_text()
    commands = [
        ("build", lambda d: ["build", str(slow_punch), "-o", str(d / "r.npz"), "-q"], 6.0),
        ("build --checkpoint", lambda d: ["build", str(slow_punch), "-o", str(d / "r.npz"), "-q",
                                          "--checkpoint", str(d / "ck.npz"),
                                          "--checkpoint-every", "0.0001"], 6.0),
        ("punch", lambda d: ["punch", str(slow_punch), "-o", str(d / "o.csv"), "-q"], 6.0),
        ("ship", lambda d: ["ship", str(SHIP_SMALL), "--max-time", "5", "-o", str(d / "o.csv"),
                            "-q"], 6.0),
        ("ship --mode cosim", lambda d: ["ship", str(SHIP_SMALL), "--mode", "cosim",
                                         "--max-time", "5", "-o", str(d / "o.csv"), "-q"], 12.0),
    ]
    for k in range(n):
        if time.time() > deadline:
            break
        what, argv, longest = commands[k % len(commands)]
        d = work / "signal-case"
        d.mkdir()
        tmp = d / "tmp"
        tmp.mkdir()
        sigs = rng.choice([[signal.SIGINT], [signal.SIGTERM], [signal.SIGINT, signal.SIGTERM],
                           [signal.SIGTERM, signal.SIGTERM], [signal.SIGINT, signal.SIGINT]])
        delay = rng.uniform(args.signal_after, longest)
        gap = rng.uniform(0.0, 0.5)
        env = dict(os.environ, TMPDIR=str(tmp),
                   NUMBA_NUM_THREADS=os.environ.get("NUMBA_NUM_THREADS", "1"))
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "ridge_cli", *argv(d)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                cwd=d, env=env)
        time.sleep(delay)
        finished_first = proc.poll() is not None
        for j, s in enumerate(sigs):
            if j:
                time.sleep(gap)
            if proc.poll() is None:
                proc.send_signal(s)
        try:
            _, err = proc.communicate(timeout=args.timeout)
            rc = proc.returncode
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
            rc = "hang"
        wall = time.perf_counter() - t0
        names = "+".join(signal.Signals(s).name for s in sigs)
        label = f"{what}: {names} at {delay:.2f} s" + (f" (+{gap:.2f} s)" if len(sigs) > 1
                                                        else "")
        keep = {"tmp"} | ({"ck.npz"} if what == "build --checkpoint" else set())
        added = sorted(p for p in tree(d) if p not in keep)
        case = Case("signals", label, None, expect="clean")
        if rc == "hang":
            outcome, detail = "hang", err[-300:]
        elif finished_first or rc == 0:
            outcome, detail = judge(case, rc, err, wall, [])
            detail = "finished before the signal; " + detail
        elif isinstance(rc, int) and rc < 0:
            outcome, detail = "crash", f"rc {rc}: {err.strip()[-200:]}"
        else:
            lines = [ln for ln in err.splitlines() if ln.strip() and ": warning: " not in ln]
            expected = {128 + s for s in sigs}
            if "Traceback" in err or len(lines) != 1:
                outcome, detail = "traceback", f"rc {rc}: " + " | ".join(lines)[-300:]
            elif rc not in expected:
                outcome, detail = "unnamed", f"rc {rc}, expected {sorted(expected)}: {lines[0]}"
            elif added:
                outcome, detail = "leftover", f"{added[:6]}: {lines[0][:200]}"
            else:
                outcome, detail = "ok", lines[0][:200]
        count(table, records, case, outcome, detail, wall, args)
        shutil.rmtree(d, ignore_errors=True)


# --------------------------------------------------------------------------- main
def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--classes", nargs="*", default=list(CLASSES), choices=CLASSES + ("scene-fields",),
                        help="mutation classes (default: every issue-33 class; 'scene-fields' "
                             "is the issue-19 run of every scene field, minutes per scene)")
    parser.add_argument("--scale", type=float, default=1.0,
                        help="multiply the number of mutations of every class (default 1)")
    parser.add_argument("--seed", type=int, default=33, help="random seed (default 33)")
    parser.add_argument("--scenes", nargs="*", default=None, metavar="NAME",
                        help="scene-fields: scene names (default: every scenes/*.toml)")
    parser.add_argument("--timeout", type=float, default=120.0,
                        help="seconds one case may take before it counts as a hang (default 120)")
    parser.add_argument("--signal-after", type=float, default=0.5,
                        help="signals: the earliest delay after the start (default 0.5 s: "
                             "before that the interpreter has not yet run ridge's entry point)")
    parser.add_argument("--budget", type=float, default=3600.0,
                        help="stop starting cases after this many seconds (default 3600)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write every case's outcome as JSON lines to this file")
    parser.add_argument("-v", "--verbose", action="store_true", help="print every case")
    parser.add_argument("--quiet-failures", action="store_true",
                        help="do not print failing cases as they happen")
    args = parser.parse_args()
    if args.classes == ["scene-fields"]:
        return run_fields(args)
    import random
    rng = random.Random(args.seed)
    start = time.time()
    deadline = start + args.budget
    work = Path(tempfile.mkdtemp(prefix="ridge-fuzz33-"))
    table: dict = {}
    records: list = []
    s = args.scale
    try:
        cli_cases = []
        if "paths" in args.classes:
            cli_cases += list(path_cases(rng, max(1, min(8, round(4 * s)))))
        if "nesting" in args.classes:
            depths = sorted({33, 34, 64, 100, 500, 900, 2000, 10000}
                            | {rng.randint(33, 3000) for _ in range(max(0, round(2 * s)))})
            cli_cases += list(nesting_cases(rng, depths))
        if "fields" in args.classes:
            cli_cases += list(field_cases(rng, max(1, round(3 * s))))
        if "limits" in args.classes:
            cli_cases += list(limit_cases(rng, max(1, round(80 * s))))
        for cls in CLASSES:
            table.setdefault(cls, Counter()) if cls in args.classes else None
        run_cli_classes(cli_cases, args, work, table, records, deadline)
        if "fmu" in args.classes:
            run_fmu_class(max(1, round(1500 * s)), args, work, table, records, deadline)
        if "signals" in args.classes:
            run_signal_class(max(1, round(30 * s)), args, work, table, records, deadline)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    wall = time.time() - start
    if args.out is not None:
        args.out.write_text("".join(json.dumps(r) + "\n" for r in records))
    examples = table.pop("_examples", {})
    total = sum(row["mutations"] for row in table.values())
    print(f"fuzz_scenes (issue 33): {total} mutations in {wall:.0f} s, seed {args.seed}, scale "
          f"{args.scale:g}" + (" (stopped at --budget: not every case ran)"
                               if time.time() > deadline else ""))
    head = ("class", "mutations", "crash", "hang", "traceback", "silent acceptance",
            "leftover file", "unnamed")
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join("---" for _ in head) + "|")
    sums = Counter()
    for cls, row in table.items():
        cells = [row["mutations"]] + [row.get(c, 0) for c in COLUMNS]
        sums.update({k: v for k, v in zip(("mutations",) + COLUMNS, cells)})
        print(f"| {cls} | " + " | ".join(str(c) for c in cells) + " |")
    print("| all | " + " | ".join(str(sums[k]) for k in ("mutations",) + COLUMNS) + " |")
    failed = sum(sums[c] for c in COLUMNS)
    for cls, ex in examples.items():
        for line in ex:
            print(f"  {cls}: {line}")
    print("FAIL" if failed else "PASS", f"({failed} failing cases)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
