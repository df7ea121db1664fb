"""`ridge study accuracy` (ridge_studies.accuracy): runs, errors against the finest setting, resume,
the Pareto front and the recommendation."""
from __future__ import annotations

import csv
import re

import pytest

import ridge_studies.accuracy as accuracy
from dem_core.config.scene import load_scene
from ridge_cli.main import main
from tests.support.scene_blocks import tiny_punch_scene
from tests.support.shipped import SCENES_DIR, PUNCH_SMALL_SCENE, SHIP_SMALL_SCENE

SCENE = SHIP_SMALL_SCENE


def test_pareto_front_keeps_the_runs_nothing_beats():
    walls = [1.0, 2.0, 3.0, 2.5, 4.0]
    errors = [0.5, 0.1, 0.05, 0.2, 0.05]
    # (2.5, 0.2) is beaten by (2.0, 0.1); (4.0, 0.05) by (3.0, 0.05)
    assert accuracy.pareto_front(walls, errors) == [0, 1, 2]


def test_study_of_the_step_knob_converges_resumes_and_recommends(tmp_path, monkeypatch, capsys):
    # the step knob with two communication steps and its monolithic reference; 0.3 s takes in
    # the first 0.15 s of bow contact (the shipped ridge's rubble meets the bow at 0.153 s; at
    # 0.2 s, 0.05 s of contact, the pre-contact coupling error dominated and did not halve)
    monkeypatch.setitem(accuracy.KNOBS["ship"], "step", [0.02, 0.01, "monolithic"])
    out = tmp_path / "study"
    argv = ["study", "accuracy", str(SCENE), "-o", str(out), "--knobs", "step",
            "--max-time", "0.3", "--tolerance", "1e-4", "--workers", "2", "-q"]
    assert main(argv) == 0
    with open(out / "study.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["value"] for r in rows] == ["0.02", "0.01", "monolithic"]
    assert set(rows[0]) >= {"knob", "value", "wall_s", "rms", "min_speed", "min_time",
                            "mean_force", "dem_steps", "pieces"}
    rms = [float(r["rms"]) for r in rows]
    assert rms[2] == 0.0 and 0.0 < rms[1] < rms[0] < 1e-4  # halving H halves the error
    assert all(int(r["pieces"]) == 163 and float(r["wall_s"]) > 0 for r in rows)
    assert (out / "step.png").read_bytes()[:4] == b"\x89PNG"
    text = capsys.readouterr().out
    # the recommendation: the cheapest (by measured wall time) setting within the tolerance
    meeting = [r for r in rows[:2] if float(r["rms"]) <= 1e-4]
    best = min(meeting, key=lambda r: float(r["wall_s"]))["value"]
    assert "3 run(s) made" in text and f"step: cheapest within rms <= 0.0001: {best} " in text
    assert f"combined {{'step': {best}}}" in text
    # a rerun finds every run and runs nothing
    assert main(argv) == 0
    assert "0 run(s) made, 3 found" in capsys.readouterr().out


def test_unknown_knob_is_refused_before_any_run(tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["study", "accuracy", str(SCENE), "-o", str(out), "--knobs", "speed"]) == 2
    assert "'speed' is not a knob of a ship scene" in capsys.readouterr().err
    assert not out.exists()


# ---------------------------------------------------------------- ridge knobs: shape, thickness

# a 0.6 s creation of about 20 polygon pieces and a fast punch, 0.1 s of it per run
TINY = tiny_punch_scene("study_tiny", 'rubble_shape = "polygon"')


def test_plan_has_the_ridge_knobs_and_each_run_once():
    for name in ("ship_small", "punch_small"):
        scene = load_scene(SCENES_DIR / f"{name}.toml")
        plan = accuracy.plan_study(scene)
        keys = [s.key for s in plan]
        assert keys[-5:] == ["shape=box", "shape=polygon", "thickness=1.5", "thickness=1.25",
                             "thickness=1.0"]
        files = accuracy.run_files(scene, plan)
        shared = {}
        for s in plan:
            shared.setdefault(files[s], []).append(s.key)
        shared = {f: ks for f, ks in shared.items() if len(ks) > 1}
        # the scenes' frac is 0.1 and their sleeping is off: the runs that are the same run
        if name == "ship_small":
            assert shared == {
                "reference=monolithic": ["step=monolithic", "coupling=monolithic", "frac=0.1",
                                         "sleep=0.0", "reuse=0.0"],
                "step=0.01": ["step=0.01", "coupling=gauss-seidel"],
                "shape=polygon": ["shape=polygon", "thickness=1.0"]}
        else:
            assert shared == {"frac=0.1": ["frac=0.1", "speed=1.0", "sleep=0.0", "reuse=0.0"],
                              "shape=polygon": ["shape=polygon", "thickness=1.0"]}
        # every other file is a run of its own, with options of its own
        options = {f: accuracy._run_options(scene, s.knob, s.value) for s, f in files.items()}
        assert len({tuple(sorted(o.items())) for o in options.values()}) == len(options)


def test_box_pieces_match_the_polygon_pieces_volume_and_aspect():
    from dem_core import generate_rubble
    from dem_core.rubble.shapes import DEFAULT_PARAMS
    scene = load_scene(PUNCH_SMALL_SCENE)
    length, width = accuracy.matched_box(scene)
    (aw, bw), (al, bl) = DEFAULT_PARAMS["width_beta"], DEFAULT_PARAMS["length_beta"]
    assert length / width == pytest.approx((al / (al + bl)) / (aw / (aw + bw)), rel=1e-12)
    t = scene.ridge.rubble_thickness
    # other samples than matched_box's: the mean volumes agree within 4 standard errors (the
    # piece volumes' coefficients of variation are 0.58 and 0.30)
    polygon = generate_rubble(20000, t, shape="polygon", seed=1).volume.mean()
    box = generate_rubble(20000, t, shape="box", seed=2, box_length=length,
                          box_width=width).volume.mean()
    assert box == pytest.approx(polygon, rel=0.02)


def test_unknown_knob_names_the_valid_ones_and_help_lists_them(tmp_path, capsys):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY)
    assert main(["study", "accuracy", str(scene), "-o", str(tmp_path / "s"), "--ridge",
                 str(scene), "--knobs", "shape,hull"]) == 2
    assert ("'hull' is not a knob of a punch scene; knobs: frac, speed, sleep, reuse, shape, "
            "thickness") in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["study", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for kind, knobs in accuracy.KNOBS.items():
        assert f"{kind} {', '.join(knobs)}" in text
    for claim in ("x1.5/x1.25/x1", "DIR/ridges/<knob>=<value>.npz", "build_s"):
        assert claim in text


def test_ridge_knobs_build_once_share_runs_and_resume(tmp_path, monkeypatch, capsys):
    from dem_core.ridge.builder import build_ridge
    from dem_core.io.ridgefile import save_ridge
    scene_file = tmp_path / "tiny.toml"
    scene_file.write_text(TINY)
    built = build_ridge(load_scene(scene_file))
    given = save_ridge(tmp_path / "given.npz", built.arrays, built.metadata)
    # speed x1 and sleep 0 are the same run (the scene's own settings on the given ridge)
    monkeypatch.setitem(accuracy.KNOBS["punch"], "speed", [2.0, 1.0])
    monkeypatch.setitem(accuracy.KNOBS["punch"], "sleep", [0.01, 0.0])
    out = tmp_path / "study"
    argv = ["study", "accuracy", str(scene_file), "--ridge", str(given), "-o", str(out),
            "--knobs", "shape,thickness,speed,sleep", "--max-time", "0.1", "--tolerance",
            "1e-9", "--workers", "1"]
    assert main(argv) == 0
    text, first_err = capsys.readouterr()
    # the progress bar names each ridge while a worker builds it, and says when it is built
    for key in ("shape=box", "reference=scene", "thickness=1.5", "thickness=1.25"):
        assert f"building ridge {key}" in first_err
        assert re.search(rf"(^|\r)ridge {re.escape(key)} built in [0-9.]+ s$", first_err, re.M)
    # 9 settings, 7 runs: thickness 1 is shape polygon, sleep 0 is speed x1
    assert "7 run(s) made, 0 found" in text
    assert ("4 ridge(s) built in " in text and "shape=box, reference=scene, thickness=1.5, "
            "thickness=1.25" in text)
    ridges = sorted(p.name for p in (out / "ridges").iterdir())
    assert ridges == ["reference=scene.npz", "shape=box.npz", "thickness=1.25.npz",
                      "thickness=1.5.npz"]
    with open(out / "study.csv") as fh:
        rows = {(r["knob"], r["value"]): r for r in csv.DictReader(fh)}
    assert len(rows) == 9 and len(list((out / "runs").glob("[!c]*.json"))) == 7
    pieces = {k: int(r["pieces"]) for k, r in rows.items()}
    # thinner rubble, more pieces; boxes as large as the polygons: about as many
    assert pieces["thickness", "1.5"] < pieces["thickness", "1.25"] < pieces["thickness", "1.0"]
    assert abs(pieces["shape", "box"] - pieces["shape", "polygon"]) <= 0.2 * pieces["shape",
                                                                                   "polygon"]
    # the reference ridge is the scene's own rubble: as many pieces as the given ridge
    assert pieces["thickness", "1.0"] == pieces["shape", "polygon"] == len(built.arrays["mass"])
    assert rows["thickness", "1.0"]["run"] == rows["shape", "polygon"]["run"] == "shape=polygon"
    assert rows["sleep", "0.0"]["run"] == rows["speed", "1.0"]["run"]
    from dem_core.io.ridgefile import load_ridge
    for (knob, value), r in rows.items():
        assert (float(r["build_s"]) > 0) if knob in accuracy.RIDGE_KNOBS else r["build_s"] == ""
        assert float(r["wall_s"]) > 0
        # how each study ridge's creation ended, as the ridge file's own creation record says
        if knob in accuracy.RIDGE_KNOBS:
            name = "reference=scene" if value in ("1.0", "polygon") else f"{knob}={value}"
            creation = load_ridge(out / "ridges" / f"{name}.npz").metadata["creation"]
            assert r["ridge_ended_by"] == creation["terminated_by"]
        else:
            assert r["ridge_ended_by"] == ""
    short = sorted(f"{k}={v}" for (k, v), r in rows.items() if r["ridge_ended_by"] == "max_time")
    warned = [ln for ln in first_err.splitlines() if "ridge study: warning" in ln]
    assert warned == ([f"ridge study: warning: the ridge of {', '.join(short)} ended at "
                       "creation.max_time before the planes reversed (short of its target "
                       "profile; column ridge_ended_by): raise creation.max_time for a "
                       "like-for-like comparison"] if short else [])
    assert float(rows["shape", "polygon"]["rms"]) == 0.0 < float(rows["shape", "box"]["rms"])
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "ridges").iterdir()}
    # a rerun runs and builds nothing; a lost run is made again on the ridge already built
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "0 run(s) made, 7 found" in text and "built" not in text
    (out / "runs" / "thickness=1.5.json").unlink()
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "1 run(s) made, 6 found" in text and "built" not in text
    assert {p.name: p.stat().st_mtime_ns for p in (out / "ridges").iterdir()} == stamps
    with open(out / "study.csv") as fh:
        again = {(r["knob"], r["value"]): r for r in csv.DictReader(fh)}
    assert again["thickness", "1.5"]["build_s"] == rows["thickness", "1.5"]["build_s"]
    assert again["thickness", "1.5"]["pieces"] == rows["thickness", "1.5"]["pieces"]
    # a run file is reused only for the very same run (its fingerprint): another --max-time
    # makes the speed knob's two runs again, the one shared with sleep 0 included (here on the
    # serial executor, in this process: progress in plan order)
    from ridge_studies.executors import SerialExecutor
    shown = []
    shorter = dict(knobs=["speed"], max_time=0.05, tolerance=1e-9, executor=SerialExecutor(),
                   progress=lambda done, total, s: shown.append((done, total, s.key)))
    result = accuracy.run_study(scene_file, given, out, **shorter)
    assert (result["ran"], result["planned"], result["built"]) == (2, 2, [])
    assert shown == [(1, 2, "speed=2.0"), (2, 2, "speed=1.0")]
    assert [r["run"] for r in result["rows"]] == ["speed=2.0", rows["speed", "1.0"]["run"]]
    assert accuracy.run_study(scene_file, given, out, **shorter)["ran"] == 0
