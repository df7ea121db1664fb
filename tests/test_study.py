"""`ridge study accuracy` (studies.accuracy): runs, errors against the finest setting, resume,
the Pareto front and the recommendation."""
from __future__ import annotations

import csv
from pathlib import Path

import pytest

import studies.accuracy as accuracy
from ridge_cli.main import main

REPO_ROOT = Path(__file__).resolve().parent.parent
SCENE = REPO_ROOT / "scenes" / "ship_small.toml"


def test_pareto_front_keeps_the_runs_nothing_beats():
    walls = [1.0, 2.0, 3.0, 2.5, 4.0]
    errors = [0.5, 0.1, 0.05, 0.2, 0.05]
    # (2.5, 0.2) is beaten by (2.0, 0.1); (4.0, 0.05) by (3.0, 0.05)
    assert accuracy.pareto_front(walls, errors) == [0, 1, 2]


def test_study_of_the_step_knob_converges_resumes_and_recommends(tmp_path, monkeypatch, capsys):
    # the step knob with two communication steps and its monolithic reference; 0.2 s takes in
    # the first 0.1 s of bow contact
    monkeypatch.setitem(accuracy.KNOBS["ship"], "step", [0.02, 0.01, "monolithic"])
    out = tmp_path / "study"
    argv = ["study", "accuracy", str(SCENE), "-o", str(out), "--knobs", "step",
            "--max-time", "0.2", "--tolerance", "1e-4", "--workers", "2", "-q"]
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
