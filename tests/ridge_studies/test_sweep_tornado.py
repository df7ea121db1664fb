"""`ridge sweep` one-at-a-time design (issue 29 part 6): the design expands to one base run plus
each varied parameter alone over its values, every other field at the base scene's value; bad
designs, run knobs and ridge files stop with one line naming the key; the tornado summary on
result folders written as the sweep writes them (numbers checked by hand, sort order, files); the
run knobs reach the ship runner and the given ridge file is used, not built (ship runner faked:
no DEM run)."""
from __future__ import annotations

import copy
import csv
import json
import os

import numpy as np
import pytest

from dem_core.io.results import RunResult
from ridge_cli import main as cli
from ridge_studies.sweep import SweepError, load_sweep, prepare_outdir, run_sweep
from tests.support.shipped import SCENES_DIR

SCENES = str(SCENES_DIR)
SHIP_SMALL = os.path.join(SCENES, "ship_small.toml")
SMALL_RIDGE = os.path.join(SCENES, "ridges", "ship_small.npz")
FULL_RIDGE = os.path.join(SCENES, "ridges", "ship_ridge.npz")

OAT = f"""
[sweep]
name = "oat"
base_scene = "{SHIP_SMALL}"
kind = "ship"
design = "one_at_a_time"
frac = 0.3
sleep_speed = 0.003
contact_reuse = 0.05

[parameters]
"ship.stem_angle_deg" = [20.0, 40.0]
"ship.propeller.wake_fraction" = [0.1, 0.25, 0.3]
"ship.friction_coefficient" = [0.1, 0.3]
"ridge.center_x" = [0.45, 0.5]
"ship.max_time" = 2.0                      # one value: fixed for every task, the base included
"""


def _flat(data, prefix=""):
    out = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _resolved(scene_data):
    from dem_core.config.scene import parse_scene
    d = json.loads(json.dumps(parse_scene(copy.deepcopy(scene_data)).to_dict(), default=str))
    d.pop("source", None)
    d["scene"].pop("name")
    return _flat(d)


def _base_resolved(overrides):
    from dem_core.config.scene import parse_scene, read_scene_data
    from pathlib import Path
    data = read_scene_data(Path(SHIP_SMALL))
    for path, value in overrides.items():
        table = data
        *sections, name = path.split(".")
        for s in sections:
            table = table.setdefault(s, {})
        table[name] = value
    d = json.loads(json.dumps(parse_scene(data, base_dir=Path(SCENES)).to_dict(), default=str))
    d.pop("source", None)
    d["scene"].pop("name")
    return _flat(d)


def test_one_at_a_time_expands_to_base_plus_each_value_alone(tmp_path):
    path = tmp_path / "oat.toml"
    path.write_text(OAT)
    sweep = load_sweep(path)
    assert sweep.design == "one_at_a_time"
    assert sweep.varied == ("ship.stem_angle_deg", "ship.propeller.wake_fraction",
                            "ship.friction_coefficient", "ridge.center_x")
    assert len(sweep.tasks) == 1 + 2 + 3 + 2 + 2
    assert sweep.base_values == {"ship.stem_angle_deg": 30.0,
                                 "ship.propeller.wake_fraction": 0.2,
                                 "ship.friction_coefficient": 0.2, "ridge.center_x": 0.4}
    assert sweep.run["frac"] == 0.3 and sweep.run["sleep_speed"] == 0.003 and \
        sweep.run["contact_reuse"] == 0.05
    base = _base_resolved({"ship.max_time": 2.0})
    first = sweep.tasks[0]
    assert first.varies is None and first.name == "base"
    assert _resolved(first.scene_data) == base
    assert first.params == {**sweep.base_values, "ship.max_time": 2.0}
    seen = []
    for t in sweep.tasks[1:]:
        p = t.varies
        value = t.params[p]
        seen.append((p, value))
        assert value in sweep.parameters[p] and value != sweep.base_values[p]
        # every other parameter at its base value
        assert {q: v for q, v in t.params.items() if q != p} == \
            {q: v for q, v in first.params.items() if q != p}
        mine = _resolved(t.scene_data)
        differ = {k for k in base if mine[k] != base[k]}
        assert differ == {p}, (t.name, differ)
        assert mine[p] == value
        assert t.name == f"{p.split('.')[-1]}={value:g}"
        # ship fields share the base ridge; the ridge's position is a ridge input of its own
        assert (t.ridge_key == first.ridge_key) == (not p.startswith("ridge."))
    assert seen == [(p, v) for p in sweep.varied for v in sweep.parameters[p]]
    assert len(sweep.ridge_keys) == 3 and len({t.key for t in sweep.tasks}) == len(sweep.tasks)
    plan = sweep.plan()
    assert plan["design"] == "one_at_a_time" and plan["base_values"] == sweep.base_values
    assert [e["varies"] for e in plan["tasks"]] == [t.varies for t in sweep.tasks]

    # a listed value equal to the base scene's is the base run, not a second task
    path.write_text(OAT.replace("[20.0, 40.0]", "[20.0, 30.0, 40.0]"))
    again = load_sweep(path)
    assert len(again.tasks) == len(sweep.tasks)
    assert [t.key for t in again.tasks] == [t.key for t in sweep.tasks]


def test_shipped_assumption_sweeps_resolve():
    full = load_sweep(os.path.join(SCENES, "sweeps", "ship_assumptions.toml"))
    assert full.design == "one_at_a_time" and full.kind == "ship"
    assert (full.run["frac"], full.run["sleep_speed"], full.run["contact_reuse"]) == \
        (0.3, 0.003, 0.05)
    assert len(full.tasks) == 1 + sum(len(full.parameters[p]) for p in full.varied)
    for p in ("ship.stem_angle_deg", "ship.entrance_angle_deg", "ship.propeller.diameter",
              "ship.propeller.pitch_ratio", "ship.propeller.wake_fraction",
              "ship.propeller.thrust_deduction", "ship.propeller.self_propulsion_speed",
              "ridge.center_x", "ridge.level_ice_thickness", "ridge.freeze_bond_strength",
              "ship.surge_added_mass_fraction", "ship.friction_coefficient"):
        assert p in full.varied, p
        values = full.parameters[p]
        assert min(values) < full.base_values[p] < max(values), p
    # the base run and the ship-field tasks run on the shipped ridge (not built)
    assert str(full.ridge_file) == FULL_RIDGE
    assert full.ridge_file_key == full.tasks[0].ridge_key
    small = load_sweep(os.path.join(SCENES, "sweeps", "ship_assumptions_small.toml"))
    assert small.design == "one_at_a_time" and set(small.varied) == set(full.varied)
    assert small.ridge_file_key == small.tasks[0].ridge_key


@pytest.mark.parametrize("edit, field", [
    (('design = "one_at_a_time"', 'design = "latin"'), "sweep.design: 'latin'"),
    (('design = "one_at_a_time"', "design = 1"), "sweep.design: expected a non-empty string"),
    (('design = "one_at_a_time"', 'design = "one_at_a_time"\nzip = [["ship.stem_angle_deg", '
      '"ship.friction_coefficient"]]'), "sweep.zip: not with design = 'one_at_a_time'"),
    (("frac = 0.3", "frac = 0.0"), "sweep.frac: 0 is out of range; expected a number in (0, 1]"),
    (("sleep_speed = 0.003", 'sleep_speed = "fast"'),
     "sweep.sleep_speed: got string 'fast'; expected a number in [0, 1] m/s"),
    (("contact_reuse = 0.05", "contact_reuse = 1.5"),
     "sweep.contact_reuse: 1.5 is out of range; expected a number in [0, 1]"),
    (("frac = 0.3", 'frac = 0.3\nridge_file = "no_such.npz"'), "sweep.ridge_file: 'no_such.npz' "
                                                              "does not exist"),
    (("frac = 0.3", f'frac = 0.3\nridge_file = "{FULL_RIDGE}"'),
     "was built for another ridge input than any task's (task base: creation.max_time = 120.0 "
     "there, 30.0 here;"),
    (("[0.1, 0.25, 0.3]", "[0.1, 1.5]"), "parameters.ship.propeller.wake_fraction = 1.5"),
], ids=["unknown", "not-a-string", "zip", "frac", "sleep", "reuse", "ridge-missing",
        "ridge-other", "bad-value"])
def test_bad_one_at_a_time_sweep_stops_with_one_line_naming_the_key(tmp_path, capsys, edit,
                                                                     field):
    old, new = edit
    assert old in OAT
    path = tmp_path / "bad.toml"
    path.write_text(OAT.replace(old, new))
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    assert field in str(err.value)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "-o", str(out), "-q"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and field in lines[0]
    assert not out.exists()


def test_one_at_a_time_needs_a_parameter_of_two_values(tmp_path):
    path = tmp_path / "one.toml"
    path.write_text(f'[sweep]\nbase_scene = "{SHIP_SMALL}"\nkind = "ship"\n'
                    f'design = "one_at_a_time"\n[parameters]\n"ship.max_time" = 2.0\n')
    with pytest.raises(SweepError, match=r"sweep.design: 'one_at_a_time' needs at least one "
                                         r"parameter with two or more values"):
        load_sweep(path)


# --------------------------------------------------------------------------------------------
# The tornado summary on synthetic result folders
# --------------------------------------------------------------------------------------------
TORNADO = f"""
[sweep]
name = "tornado"
base_scene = "{SHIP_SMALL}"
kind = "ship"
design = "one_at_a_time"

[parameters]
"ship.stem_angle_deg" = [20.0, 30.0, 40.0]        # 30 is the base value
"ship.friction_coefficient" = [0.1, 0.3]
"ship.propeller.wake_fraction" = [0.1, 0.15, 0.3]
"ship.surge_added_mass_fraction" = [0.02, 0.1]     # its high run has no result
"""

# (min speed m/s, its time s) per task name, chosen by hand
FAKE = {"base": (0.30, 2.0),
        "stem_angle_deg=20": (0.32, 1.8), "stem_angle_deg=40": (0.27, 2.5),
        "friction_coefficient=0.1": (0.31, 1.9), "friction_coefficient=0.3": (0.33, 2.4),
        "wake_fraction=0.1": (0.20, 3.0), "wake_fraction=0.15": (0.25, 4.0),        # its last row
        "wake_fraction=0.3": (0.36, 1.5),
        "surge_added_mass_fraction=0.02": (0.29, 2.1)}


def _write_fake(out, task, vmin, tmin):
    t = np.linspace(0.0, 4.0, 81)
    vx = 0.37 - (0.37 - vmin) * np.exp(-((t - tmin) / 0.5) ** 2)
    vx[np.argmin(np.abs(t - tmin))] = vmin
    from ridge_studies.sweep import collect_outputs
    columns = dict(time=t, vx=vx, x=np.cumsum(vx) * 0.05)
    outputs = collect_outputs("ship", columns, {})
    assert outputs["min_speed"] == pytest.approx(vmin, abs=1e-15)
    assert outputs["time_of_min_speed"] == pytest.approx(tmin, abs=1e-12)
    folder = out / "runs" / task.key
    folder.mkdir(parents=True)
    np.savez(folder / "result.npz", **columns)
    (folder / "result.json").write_text(json.dumps(dict(key=task.key, name=task.name,
                                                        params=task.params, outputs=outputs,
                                                        wall_time=1.0)))


def test_tornado_summary_on_synthetic_results(tmp_path, capsys):
    path = tmp_path / "tornado.toml"
    path.write_text(TORNADO)
    sweep = load_sweep(path)
    assert len(sweep.tasks) == 1 + 2 + 2 + 3 + 2
    out = tmp_path / "out"
    prepare_outdir(sweep, out)
    for t in sweep.tasks:
        if t.name in FAKE:
            _write_fake(out, t, *FAKE[t.name])
    from ridge_studies.summary import summarize
    summary = summarize(out)
    assert summary["results"] == 9 and len(summary["missing"]) == 1
    tornado = summary["tornado"]
    assert tornado["base"]["min_speed"] == pytest.approx(0.30)
    assert tornado["base"]["time_of_min_speed"] == pytest.approx(2.0)
    rows = {r["parameter"]: r for r in tornado["rows"]}
    # by hand: minus the base run (0.30 m/s at 2.0 s), at the lowest and highest value
    expect = {"ship.propeller.wake_fraction": (0.1, 0.3, -0.10, 0.06, 1.0, -0.5, 0.16),
              "ship.stem_angle_deg": (20.0, 40.0, 0.02, -0.03, -0.2, 0.5, 0.05),
              "ship.friction_coefficient": (0.1, 0.3, 0.01, 0.03, -0.1, 0.4, 0.03)}
    for p, (lo, hi, dlo, dhi, tlo, thi, swing) in expect.items():
        r = rows[p]
        assert (r["low_value"], r["high_value"]) == (lo, hi)
        assert r["d_min_speed_low"] == pytest.approx(dlo, abs=1e-12)
        assert r["d_min_speed_high"] == pytest.approx(dhi, abs=1e-12)
        assert r["d_min_speed_low_pct"] == pytest.approx(100 * dlo / 0.30, abs=1e-9)
        assert r["d_min_speed_high_pct"] == pytest.approx(100 * dhi / 0.30, abs=1e-9)
        assert r["d_time_of_min_speed_low"] == pytest.approx(tlo, abs=1e-9)
        assert r["d_time_of_min_speed_high"] == pytest.approx(thi, abs=1e-9)
        assert r["swing_min_speed"] == pytest.approx(swing, abs=1e-12)
    assert rows["ship.stem_angle_deg"]["base_value"] == 30.0
    assert rows["ship.stem_angle_deg"]["runs"] == 2          # 30 = the base run
    miss = rows["ship.surge_added_mass_fraction"]
    assert miss["d_min_speed_low"] == pytest.approx(-0.01, abs=1e-12)
    assert np.isnan(miss["d_min_speed_high"]) and np.isnan(miss["swing_min_speed"])
    # sorted by the bar's length, the row without its high result last
    order = ["ship.propeller.wake_fraction", "ship.stem_angle_deg",
             "ship.friction_coefficient", "ship.surge_added_mass_fraction"]
    assert [r["parameter"] for r in tornado["rows"]] == order
    with open(out / "tornado.csv") as fh:
        table = list(csv.DictReader(fh))
    assert [r["parameter"] for r in table] == order and [r["rank"] for r in table] == \
        ["1", "2", "3", "4"]
    assert float(table[0]["d_min_speed_low"]) == pytest.approx(-0.10, abs=1e-9)
    assert float(table[0]["d_min_speed_low_pct"]) == pytest.approx(-100 / 3, abs=1e-6)
    assert float(table[1]["d_time_of_min_speed_high"]) == pytest.approx(0.5, abs=1e-9)
    assert table[3]["d_min_speed_high"] == ""
    assert (out / "tornado.png").stat().st_size > 10_000
    md = (out / "tornado.md").read_text()
    assert "| ship.propeller.wake_fraction | 0.2 | 0.1 / 0.3 | -0.1 | 0.06 |" in md
    assert tornado["min_at_end"] == ["wake_fraction=0.15"] and tornado["min_at_start"] == []
    assert "1 run(s) have the minimum speed at its last row" in md
    assert not (out / "summary.csv").exists()                 # the tornado replaces it
    with open(out / "runs.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 9
    # the CLI prints the table
    assert cli.main(["sweep", "summarize", str(out)]) == 0
    text = capsys.readouterr().out
    assert "base run: min_speed 0.3, time_of_min_speed 2" in text
    assert "ship.propeller.wake_fraction 0.1 / 0.3: d min_speed -0.1 / +0.06" in text


def test_run_knobs_reach_the_runner_and_the_given_ridge_is_used(tmp_path, monkeypatch):
    """The whole sweep path with the ship runner faked: the [sweep] accuracy knobs are passed to
    run_ship, the ridge comes from [sweep] ridge_file (copied, not built), a rerun runs nothing
    and the tornado is written."""
    ship_run = pytest.importorskip("ridge_cosim.ship_run")
    calls = []

    def fake_run_ship(scene, ridge, **kw):
        calls.append((scene.ship.stem_angle_deg, kw))
        assert ridge.n_bodies > 0
        t = np.linspace(0.0, 1.0, 11)
        vx = 0.37 - 0.001 * scene.ship.stem_angle_deg * np.sin(np.pi * t)
        columns = {c: np.zeros_like(t) for c in ship_run.CSV_COLUMNS}
        columns.update(time=t, vx=vx)
        return RunResult(columns, dict(min_speed=float(vx.min())))

    monkeypatch.setattr(ship_run, "run_ship", fake_run_ship)
    path = tmp_path / "knobs.toml"
    path.write_text(OAT.replace("frac = 0.3", f'frac = 0.3\nridge_file = "{SMALL_RIDGE}"')
                    .replace('"ridge.center_x" = [0.45, 0.5]\n', ""))
    sweep = load_sweep(path)
    assert len(sweep.ridge_keys) == 1 and sweep.ridge_file_key == sweep.ridge_keys[0]
    out = tmp_path / "out"
    report = run_sweep(sweep, out, serial=True, quiet=True)
    assert report.ran == len(sweep.tasks) == 8 and not report.failed
    assert report.ridges_submitted == 0
    ridge = out / "ridges" / f"{sweep.ridge_file_key}.npz"
    assert ridge.read_bytes() == open(SMALL_RIDGE, "rb").read()
    for _, kw in calls:
        assert (kw["frac"], kw["sleep_speed"], kw["contact_reuse"]) == (0.3, 0.003, 0.05)
    rows = {r["parameter"]: r for r in report.summary["tornado"]["rows"]}
    assert rows["ship.stem_angle_deg"]["d_min_speed_low"] == pytest.approx(0.01, abs=1e-12)
    assert rows["ship.stem_angle_deg"]["d_min_speed_high"] == pytest.approx(-0.01, abs=1e-12)
    assert rows["ship.friction_coefficient"]["swing_min_speed"] == 0.0
    assert (out / "tornado.png").is_file() and (out / "tornado.csv").is_file()
    first = next(iter((out / "runs").iterdir()))
    assert "run with --frac 0.3 --sleep-speed 0.003 --contact-reuse 0.05" in \
        (first / "scene.toml").read_text()
    again = run_sweep(load_sweep(path), out, serial=True, quiet=True)
    assert again.ran == 0 and again.skipped == 8 and len(calls) == 8
