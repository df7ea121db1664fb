"""`ridge sweep` (issue 16): 6 seeds of a tiny punch on a local Dask cluster of two worker
processes, one of them killed mid-sweep, give the same results as the same tasks run serially;
a rerun runs nothing; ridges are shared and built once; an interrupted sweep resumes; bad sweep
files stop before any task with the field named; the summary's statistics."""
from __future__ import annotations

import csv
import importlib.util
import json
import os
import shutil
import signal
import time
from collections import Counter

import numpy as np
import pytest

from ridge_cli import main as cli
from tests.support.scene_blocks import tiny_punch_scene
from ridge_studies.sweep import SweepError, load_sweep, read_events, run_sweep
from tests.support.shipped import SCENES_DIR

SCENES = str(SCENES_DIR)

# a creation stopped at 0.6 s (about 15 box pieces) and a short, fast punch: ~0.5 s a task
TINY = tiny_punch_scene("sweep_tiny")

N_SEEDS = 6     # 8 before issue 30 part 5: 6 check the same, two tasks fewer per run
SEEDS = f"""
[sweep]
name = "tiny_seeds"
base_scene = "tiny.toml"
kind = "punch"

[parameters]
"scene.seed" = {{ start = 0, stop = {N_SEEDS - 1} }}
"""


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep_files")
    (d / "tiny.toml").write_text(TINY)
    (d / "seeds.toml").write_text(SEEDS)
    return d


def _columns(folder):
    with np.load(folder / "result.npz", allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def _starts(events):
    return [(e, k) for _, _, e, k in events if e.endswith("-start")]


# --------------------------------------------------------------------------------------------
def test_example_sweep_files_resolve_their_tasks():
    punch = load_sweep(os.path.join(SCENES, "sweeps", "sweep_punch_seeds.toml"))
    assert punch.kind == "punch" and punch.varied == ("scene.seed",)
    assert [t.params["scene.seed"] for t in punch.tasks] == list(range(8))
    assert [t.scene_data["scene"]["seed"] for t in punch.tasks] == list(range(8))
    assert len({t.key for t in punch.tasks}) == 8 and len(punch.ridge_keys) == 8
    assert all(t.key.startswith(f"seed={i}__") for i, t in enumerate(punch.tasks))

    ship = load_sweep(os.path.join(SCENES, "sweeps", "sweep_ship_speeds.toml"))
    assert ship.kind == "ship" and ship.run["mode"] == "monolithic"
    assert len(ship.tasks) == 12
    for t in ship.tasks:     # zipped: the initial surge velocity follows the speed
        assert t.params["ship.initial_velocity"][0] == \
            t.params["ship.propeller.self_propulsion_speed"]
        assert t.scene_data["ship"]["propeller"]["self_propulsion_speed"] == \
            t.params["ship.propeller.self_propulsion_speed"]
    # the ridge does not depend on the ship fields: 3 seeds, 3 ridges for 12 runs
    assert len(ship.ridge_keys) == 3


@pytest.mark.parametrize("sweep, field", [
    ('[sweep]\nbase_scene = "tiny.toml"\nkind = "punch"\n[parameters]\n'
     '"ridge.void_fration" = [0.5, 0.6]\n', "parameters.ridge.void_fration"),
    ('[sweep]\nbase_scene = "tiny.toml"\nkind = "punch"\n[parameters]\n'
     '"hull.length" = [1.0]\n', "parameters.hull.length"),
    ('[sweep]\nbase_scene = "tiny.toml"\nkind = "punch"\n[parameters]\n'
     '"ridge.void_fraction" = { start = 0.6, stop = 0.4, num = 3 }\n',
     "parameters.ridge.void_fraction: bad range"),
    ('[sweep]\nbase_scene = "tiny.toml"\nkind = "punch"\n[parameters]\n'
     '"punch.speed" = { start = 0.1, stop = 0.2, step = 0 }\n', "parameters.punch.speed: bad "
                                                                 "range"),
    ('[sweep]\nbase_scene = "tiny.toml"\nkind = "punch"\n[parameters]\n'
     '"scene.seed" = { start = 0, stop = 3, num = 0 }\n', "parameters.scene.seed: bad range"),
    ('[sweep]\nbase_scene = "tiny.toml"\nkind = "punch"\n[parameters]\n'
     '"ridge.void_fraction" = [0.5, 1.5]\n', "parameters.ridge.void_fraction = 1.5"),
    ('[sweep]\nbase_scene = "no_such_scene.toml"\nkind = "punch"\n', "sweep.base_scene"),
    ('[sweep]\nbase_scene = "tiny.toml"\nkind = "ship"\n', "sweep.kind"),
    ('[sweep]\nbase_scene = "tiny.toml"\nkind = "punch"\noutputs = ["min_speed"]\n',
     "sweep.outputs"),
    ('[sweep]\nbase_scene = "tiny.toml"\nkind = "punch"\nzip = [["scene.seed", "punch.speed"]]'
     '\n[parameters]\n"scene.seed" = [1, 2]\n"punch.speed" = [0.1]\n', "sweep.zip"),
    ('[sweep]\nbase_scene = "tiny.toml"\nkind = "punch"\nseeds = 8\n', "sweep.seeds"),
], ids=lambda v: v if not v.startswith("[sweep]") else "")
def test_bad_sweep_file_stops_before_any_task_naming_the_field(files, tmp_path, capsys, sweep,
                                                               field):
    path = files / f"bad_{abs(hash(sweep))}.toml"
    path.write_text(sweep)
    with pytest.raises(SweepError, match=None) as err:
        load_sweep(path)
    assert field in str(err.value)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "-o", str(out), "-q"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ridge sweep: error:") and field in lines[0]
    assert not out.exists()          # nothing written, no task started


def test_ship_sweep_values_are_checked_against_the_ship_scene(tmp_path):
    ship_scene = os.path.abspath(os.path.join(SCENES, "ship_small.toml"))
    bad = tmp_path / "ship.toml"
    bad.write_text(f'[sweep]\nbase_scene = "{ship_scene}"\nkind = "ship"\nmode = "fmu"\n')
    with pytest.raises(SweepError, match="sweep.mode"):
        load_sweep(bad)
    bad.write_text(f'[sweep]\nbase_scene = "{ship_scene}"\nkind = "ship"\n[parameters]\n'
                   f'"ship.initial_velocity" = [0.3, 0.0, 0.0]\n')
    with pytest.raises(SweepError, match=r"parameters.ship.initial_velocity: a vec3 field"):
        load_sweep(bad)
    bad.write_text(f'[sweep]\nbase_scene = "{ship_scene}"\nkind = "ship"\n[parameters]\n'
                   f'"ship.propeller.pitch_ratio" = [1.0, 2.0]\n')
    with pytest.raises(SweepError, match=r"parameters.ship.propeller.pitch_ratio = 2.0"):
        load_sweep(bad)


def test_ship_sweep_without_the_ship_runner_starts_no_task(tmp_path, monkeypatch):
    """An installation without ridge_cosim.ship_run (the ship runner) refuses a ship sweep before any
    task or folder; the runner is hidden from the finder here (it exists in this checkout)."""
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None
                        if name == "ridge_cosim.ship_run" else real_find_spec(name, *a))
    sweep = load_sweep(os.path.join(SCENES, "sweeps", "sweep_ship_speeds.toml"))
    with pytest.raises(SweepError, match="ridge_cosim.ship_run"):
        run_sweep(sweep, tmp_path / "out", quiet=True)
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def serial(files, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "out"
    report = run_sweep(load_sweep(files / "seeds.toml"), out, serial=True, quiet=True)
    assert report.ran == N_SEEDS and not report.failed
    return out


def test_killed_worker_loses_only_its_running_task_and_results_match_serial(files, serial,
                                                                            tmp_path):
    out = tmp_path / "dask"
    kills = []          # (pid, event, key) of each kill that landed on a running task

    def kill_a_running_task(_):
        if kills:
            return
        deadline = time.time() + 20
        while time.time() < deadline and not kills:
            running = {}
            for _, proc, event, key in read_events(out):
                what, stage = event.rsplit("-", 1)
                if stage == "start":
                    running[(what, key)] = proc
                elif stage == "done":
                    running.pop((what, key), None)
            for (what, key), proc in running.items():
                pid = int(proc.rsplit("-", 1)[1])
                os.kill(pid, signal.SIGKILL)
                time.sleep(0.2)
                last = [e for e in read_events(out) if e[1] == proc][-1]
                if last[2] == f"{what}-start" and last[3] == key:   # it died in that task
                    kills.append((proc, what, key))
                break
            time.sleep(0.01)

    report = run_sweep(load_sweep(files / "seeds.toml"), out, workers=2, quiet=True,
                       on_result=kill_a_running_task, dashboard_address=":0")
    assert not report.failed and report.ran == N_SEEDS
    assert len(kills) == 1, "no worker was killed while running a task"

    # all the results, bit for bit those of the serial run (same keys, same columns)
    keys = sorted(p.name for p in (serial / "runs").iterdir())
    assert len(keys) == N_SEEDS
    assert sorted(p.name for p in (out / "runs").iterdir()) == keys   # no leftovers
    for key in keys:
        a, b = _columns(serial / "runs" / key), _columns(out / "runs" / key)
        assert a.keys() == b.keys()
        for name in a:
            assert np.array_equal(a[name], b[name]), (key, name)

    # the killed task ran again elsewhere; nothing else ran twice
    events = read_events(out)
    proc, what, key = kills[0]
    assert any(e == f"{what}-done" and k == key and p != proc for _, p, e, k in events)
    starts = _starts(events)
    assert len(starts) == 2 * N_SEEDS + 1      # the ridges, the punches, the killed one again
    twice = [s for s, n in Counter(starts).items() if n > 1]
    assert twice == [(f"{what}-start", key)] and Counter(starts)[twice[0]] == 2
    for stage in ("ridge-done", "run-done"):
        done = [k for _, _, e, k in events if e == stage]
        assert len(done) == len(set(done)) == N_SEEDS     # every ridge built once, every run once

    # a rerun of the finished sweep runs no task (no cluster, no event, files untouched)
    stamps = {k: (out / "runs" / k / "result.npz").stat().st_mtime_ns for k in keys}
    again = run_sweep(load_sweep(files / "seeds.toml"), out, workers=2, quiet=True)
    assert again.ran == 0 and again.skipped == N_SEEDS and again.ridges_submitted == 0
    assert read_events(out) == events
    assert {k: (out / "runs" / k / "result.npz").stat().st_mtime_ns for k in keys} == stamps


def test_sweep_tasks_on_the_study_process_pool_write_the_serial_results(files, serial, tmp_path):
    """One task type, one executor interface: two of the sweep's tasks on the process pool the
    accuracy study runs on write, each in its own folder, the serial run's results bit for bit;
    a task whose result is there is found, not run again, and its ridge not built."""
    from ridge_studies.executors import ProcessPoolExecutor
    from ridge_studies.sweep import prepare_outdir
    sweep = load_sweep(files / "seeds.toml")
    out = prepare_outdir(sweep, tmp_path / "pool")
    tasks = [t.run_task(sweep) for t in sweep.tasks[:2]]
    shutil.copytree(serial / "runs" / tasks[1].key, out / "runs" / tasks[1].key)
    (out / "ridges").mkdir()
    shutil.copyfile(serial / "ridges" / f"{tasks[1].ridge_key}.npz",
                    out / "ridges" / f"{tasks[1].ridge_key}.npz")
    seen = []
    ProcessPoolExecutor(1).run(tasks, out, lambda task, report, error: seen.append(
        (task.key, report["status"], error)))
    assert sorted(seen) == [(tasks[0].key, "ran", None), (tasks[1].key, "found", None)]
    a, b = _columns(serial / "runs" / tasks[0].key), _columns(out / "runs" / tasks[0].key)
    assert a.keys() == b.keys() and all(np.array_equal(a[n], b[n]) for n in a)
    starts = [(e, k) for _, _, e, k in read_events(out) if e.endswith("-start")]
    assert starts == [("ridge-start", tasks[0].ridge_key), ("run-start", tasks[0].key)]


def test_summary_statistics_over_the_seeds(serial, capsys):
    assert cli.main(["sweep", "summarize", str(serial)]) == 0
    printed = capsys.readouterr().out
    assert f"{N_SEEDS} of {N_SEEDS} tasks have results" in printed
    peaks, plateaus = [], []
    for folder in sorted((serial / "runs").iterdir()):
        c = _columns(folder)
        record = json.loads((folder / "result.json").read_text())
        keel = record["info"]["keel_depth"]
        peaks.append(c["resistance"].max())
        plateaus.append(c["resistance"][c["depth"] >= keel].mean())
    with open(serial / "summary.csv") as fh:
        rows = {r["output"]: r for r in csv.DictReader(fh)}
    for name, values in (("peak_resistance", peaks), ("plateau_resistance", plateaus)):
        r = rows[name]
        assert int(r["n"]) == N_SEEDS and r["unit"] == "N"
        assert float(r["mean"]) == pytest.approx(np.mean(values), rel=1e-9)
        assert float(r["std"]) == pytest.approx(np.std(values, ddof=1), rel=1e-9)
        p5, p50, p95 = np.percentile(values, [5, 50, 95])
        assert float(r["p5"]) == pytest.approx(p5, rel=1e-9, abs=1e-12)
        assert float(r["p95"]) == pytest.approx(p95, rel=1e-9, abs=1e-12)
        assert float(r["p50"]) == pytest.approx(p50, rel=1e-9, abs=1e-12)
    assert float(rows["peak_resistance"]["cv"]) == pytest.approx(
        np.std(peaks, ddof=1) / np.mean(peaks), rel=1e-9)
    # the band of the resistance curves at one depth = the statistics of the interpolations
    with open(serial / "bands.csv") as fh:
        band = [r for r in csv.DictReader(fh) if r["output"] == "resistance_curve"]
    assert len(band) == 201
    row = max(band, key=lambda r: int(r["n"]) * 1e3 + float(r["mean"] or 0))
    x = float(row["x"])
    at = [np.interp(x, _columns(f)["depth"], _columns(f)["resistance"])
          for f in sorted((serial / "runs").iterdir())]
    assert int(row["n"]) == N_SEEDS
    assert float(row["mean"]) == pytest.approx(np.mean(at), rel=1e-8)
    assert float(row["p95"]) == pytest.approx(np.percentile(at, 95), rel=1e-8)
    assert (serial / "summary.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_shared_ridges_built_once_resume_and_the_scene_each_task_ran(files, tmp_path, capsys):
    from dem_core.punch import read_punch_csv
    from dem_core.config.scene import load_scene, parse_scene
    sweep_file = files / "speeds.toml"
    sweep_file.write_text('[sweep]\nname = "tiny_speeds"\nbase_scene = "tiny.toml"\n'
                          'kind = "punch"\n[parameters]\n"scene.seed" = [0, 1]\n'
                          '"punch.speed" = { start = 0.2, stop = 0.25, num = 2 }\n')
    sweep = load_sweep(sweep_file)
    assert len(sweep.tasks) == 4 and len(sweep.ridge_keys) == 2
    out = tmp_path / "out"
    report = run_sweep(sweep, out, serial=True, quiet=True)
    assert report.ran == 4 and report.ridges_submitted == 2
    events = read_events(out)
    assert sorted(e for _, _, e, _ in events).count("ridge-start") == 2   # shared: built once
    assert sorted(p.name for p in (out / "ridges").iterdir()) == \
        sorted(f"{k}.npz" for k in sweep.ridge_keys)

    # interrupted sweep: one result missing -> only that task runs again, no ridge is rebuilt
    lost = sweep.tasks[1]                  # seed 0, speed 0.25 (product in file order)
    shutil.rmtree(out / "runs" / lost.key)
    again = run_sweep(load_sweep(sweep_file), out, serial=True, quiet=True)
    assert again.ran == 1 and again.skipped == 3 and again.ridges_submitted == 0
    assert _starts(read_events(out)[len(events):]) == [("run-start", lost.key)]

    # each task folder holds the scene it ran: it loads to the resolved scene, and `ridge
    # punch` with it and the shared ridge repeats the run
    folder = out / "runs" / lost.key
    record = json.loads((folder / "result.json").read_text())
    assert record["params"] == {"scene.seed": 0, "punch.speed": 0.25}
    ran = load_scene(folder / "scene.toml").to_dict()
    want = parse_scene(json.loads(json.dumps(lost.scene_data))).to_dict()
    ran.pop("source"), want.pop("source")
    assert ran == want and ran["punch"]["speed"] == 0.25 and ran["scene"]["seed"] == 0
    csv_out = tmp_path / "again.csv"
    assert cli.main(["punch", str(folder / "scene.toml"), "--ridge",
                     str(out / "ridges" / f"{lost.ridge_key}.npz"), "-o", str(csv_out),
                     "-q"]) == 0
    a, b = read_punch_csv(folder / "punch.csv"), read_punch_csv(csv_out)
    for name in ("depth", "force", "force_net"):
        assert np.array_equal(a[name], b[name])

    # a failing task (its ridge file damaged) is reported, writes no folder, and the others
    # stay; once the ridge is gone, the rerun builds it again and finishes the task
    other = sweep.tasks[3]                   # seed 1, speed 0.25
    shutil.rmtree(out / "runs" / other.key)
    damaged = out / "ridges" / f"{other.ridge_key}.npz"
    damaged.write_bytes(damaged.read_bytes()[:1000])
    failed = run_sweep(load_sweep(sweep_file), out, serial=True, quiet=True)
    assert failed.ran == 0 and list(failed.failed) == [other.key]
    assert "RidgeFileError" in failed.failed[other.key] and "\n" not in failed.failed[other.key]
    assert not (out / "runs" / other.key).exists() and len(list((out / "runs").iterdir())) == 3
    damaged.unlink()
    fixed = run_sweep(load_sweep(sweep_file), out, serial=True, quiet=True)
    assert fixed.ran == 1 and not fixed.failed and fixed.ridges_submitted == 1

    # grouped summary: one group per punch speed, two seeds each
    with open(out / "summary.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["output"] == "peak_resistance"]
    assert [(float(r["punch.speed"]), int(r["n"])) for r in rows] == [(0.2, 2), (0.25, 2)]


def test_cli_help_and_usage_errors(tmp_path, capsys):
    with pytest.raises(SystemExit) as done:
        cli.main(["sweep", "--help"])
    assert done.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for claim in ("ridge sweep SWEEP.toml -o DIR [--scheduler ADDRESS] [--workers N]",
                  "ridge sweep summarize DIR", "local Dask cluster",
                  "--numba-threads", "plan.json", "scene.toml", "summary.csv", "bands.csv",
                  "summary.png", "resumes", "killed worker"):
        assert claim in text, claim
    for argv, message in (
            (["sweep", "x.toml"], "-o/--output"),
            (["sweep", "summarize"], "summarize: needs"),
            (["sweep", "summarize", str(tmp_path)], "holds no sweep"),
            (["sweep", "x.toml", "-o", str(tmp_path / "o"), "--workers", "0"], "--workers"),
            (["sweep", "x.toml", "-o", str(tmp_path / "o"), "--scheduler", "tcp://h:1",
              "--workers", "2"], "--workers"),
            (["sweep", str(tmp_path / "none.toml"), "-o", str(tmp_path / "o")], "no such file")):
        assert cli.main(argv) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], (argv, lines)
    assert not (tmp_path / "o").exists()


def test_ship_summary_velocity_band_and_minimum_speed_distribution(tmp_path):
    """The ship kind's summary on result folders written as a sweep task writes them (columns of
    a ship RunResult): one group per speed, the band of vx(t) and the minimum-speed statistics."""
    from ridge_studies.summary import summarize
    from ridge_studies.sweep import collect_outputs
    sweep = load_sweep(os.path.join(SCENES, "sweeps", "sweep_ship_speeds.toml"))
    out = tmp_path / "ship"
    from ridge_studies.sweep import prepare_outdir
    prepare_outdir(sweep, out)
    rng = np.random.default_rng(3)
    expected = {}
    for t in sweep.tasks[:6]:                       # two speeds x three seeds
        v0 = t.params["ship.propeller.self_propulsion_speed"]
        time_ = np.linspace(0.0, 4.0 + rng.uniform(0, 1), 60)
        vx = v0 - 0.1 * np.sin(np.pi * time_ / time_[-1]) * rng.uniform(0.5, 1.5)
        columns = dict(time=time_, x=np.cumsum(vx) * 0.05, z=0 * time_, pitch=0 * time_, vx=vx,
                       ridge_fx=-vx, ridge_fz=0 * time_, level_ice_fx=-vx, thrust=0 * time_ + 1)
        outputs = collect_outputs("ship", columns, {})
        assert outputs["min_speed"] == vx.min()
        assert outputs["mean_speed"] == pytest.approx(np.trapezoid(vx, time_) / time_[-1])
        expected.setdefault(v0, []).append(outputs["min_speed"])
        folder = out / "runs" / t.key
        folder.mkdir(parents=True)
        np.savez(folder / "result.npz", **columns)
        (folder / "result.json").write_text(json.dumps(dict(key=t.key, params=t.params,
                                                            outputs=outputs, wall_time=1.0)))
    summary = summarize(out)
    assert summary["results"] == 6 and len(summary["missing"]) == 6
    assert [g["runs"] for g in summary["groups"]] == [3, 3]
    for g in summary["groups"]:
        v0 = g["params"]["ship.propeller.self_propulsion_speed"]
        s = g["scalars"]["min_speed"]
        assert s["mean"] == pytest.approx(np.mean(expected[v0]), rel=1e-12)
        assert s["std"] == pytest.approx(np.std(expected[v0], ddof=1), rel=1e-12)
        band = g["bands"]["velocity_curve"]
        assert band["n"][0] == 3 and band["mean"][0] == pytest.approx(v0)
    with open(out / "summary.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["output"] == "min_speed"]
    assert [float(r["ship.propeller.self_propulsion_speed"]) for r in rows] == [0.25, 0.37]
    assert (out / "summary.png").is_file() and (out / "bands.csv").is_file()


def test_ship_sweep_runs_build_and_ship_and_collects_the_minimum_speed(tmp_path):
    """build + ship (monolithic) at two speeds through one shared tiny ridge: fixed overrides
    shrink the small ship scene's ridge and ride (0.3 s)."""
    ship_scene = os.path.abspath(os.path.join(SCENES, "ship_small.toml"))
    sweep_file = tmp_path / "ship_tiny.toml"
    sweep_file.write_text(f"""
[sweep]
name = "ship_tiny"
base_scene = "{ship_scene}"
kind = "ship"
mode = "monolithic"
zip = [["ship.propeller.self_propulsion_speed", "ship.initial_velocity"]]

[parameters]
"ship.propeller.self_propulsion_speed" = [0.3, 0.4]
"ship.initial_velocity" = [[0.3, 0.0, 0.0], [0.4, 0.0, 0.0]]
"scene.seed" = 5
"ship.max_time" = 0.3
"ridge.width_waterline" = 0.5
"ridge.keel_height" = 0.08
"ridge.rubble_thickness" = 0.03
"ridge.level_ice_thickness" = 0.005
"ridge.rubble_shape" = "box"
"ridge.box_length" = 0.08
"ridge.box_width" = 0.08
"ridge.frac" = 0.2
"creation.reversal_duration" = 0.5
"creation.max_time" = 0.6
""")
    sweep = load_sweep(sweep_file)
    assert len(sweep.tasks) == 2 and len(sweep.ridge_keys) == 1
    out = tmp_path / "out"
    report = run_sweep(sweep, out, serial=True, quiet=True)
    assert report.ran == 2 and not report.failed and report.ridges_submitted == 1
    for t in sweep.tasks:
        folder = out / "runs" / t.key
        c = _columns(folder)
        for name in ("time", "x", "z", "pitch", "vx", "ridge_fx", "ridge_fz", "level_ice_fx",
                     "thrust"):
            assert c[name].size == c["time"].size > 1, name
        record = json.loads((folder / "result.json").read_text())
        assert record["outputs"]["min_speed"] == c["vx"].min() == record["info"]["min_speed"]
        assert record["info"]["mode"] == "monolithic"
        assert (folder / "ship.csv").is_file()
    with open(out / "summary.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["output"] == "min_speed"]
    assert [float(r["ship.propeller.self_propulsion_speed"]) for r in rows] == [0.3, 0.4]
    with open(out / "bands.csv") as fh:
        assert {r["output"] for r in csv.DictReader(fh)} == {"velocity_curve"}


def test_interrupted_sweep_resumes_on_a_running_cluster(files, serial, tmp_path):
    """--scheduler: the two tasks an interrupted sweep lacks go to a running cluster (which stays
    up); the ridges already built are not rebuilt; the results equal the serial ones."""
    from distributed import LocalCluster
    out = tmp_path / "resume"
    shutil.copytree(serial, out)
    keys = sorted(p.name for p in (out / "runs").iterdir())
    for key in keys[2:4]:
        shutil.rmtree(out / "runs" / key)
    before = read_events(out)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0",
                      env={"NUMBA_NUM_THREADS": "1"}) as cluster:
        report = run_sweep(load_sweep(files / "seeds.toml"), out,
                           scheduler=cluster.scheduler_address, quiet=True)
        assert report.ran == 2 and report.skipped == N_SEEDS - 2 and report.ridges_submitted == 0
        assert cluster.scheduler_info["workers"]         # still running: not ours to close
    new = read_events(out)[len(before):]
    assert sorted(k for _, _, e, k in new if e == "run-start") == keys[2:4]
    assert not [e for _, _, e, _ in new if e.startswith("ridge-")]
    for key in keys:
        a, b = _columns(serial / "runs" / key), _columns(out / "runs" / key)
        assert all(np.array_equal(a[n], b[n]) for n in a)
