"""Issue 33, part 3 (one limit policy for work) and part 4 (refusals name what the user typed):
each test here failed before its change. Quick: nothing here runs a simulation."""
from __future__ import annotations

import dataclasses
import os
import time

import numpy as np
import pytest

from dem_core.engine.limits import MAX_STEPS, RunLimitError
from ridge_cli import main as cli
from tests.support.shipped import PUNCH_SMALL_SCENE, SHIP_SMALL_SCENE, SHIP_SMALL_RIDGE

SHIP_SMALL = SHIP_SMALL_SCENE


def one_line(err: str, *words) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, lines
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def box(a, b, c):
    return np.array([[x, y, z] for x in (-a / 2, a / 2) for y in (-b / 2, b / 2)
                     for z in (-c / 2, c / 2)])


def world(young=1e5):
    from dem_core.engine.world import WorldBuilder
    wb = WorldBuilder()
    for i in range(2):
        wb.add_body(box(0.05, 0.05, 0.02), position=(0.1 * i, 0, -0.05), density=900.0,
                    young_modulus=young, friction=0.5)
    return wb.build()


# ------------------------------------------------------------------ communication steps
@pytest.mark.parametrize("mode", ["cosim", "osp"])
def test_ship_communication_steps_beyond_the_limit_are_refused_before_the_run(tmp_path, capsys,
                                                                             mode):
    """--step 1e-9: ~1e10 communication steps for ship_small's max_time; the 1e8 limit counted
    only the DEM steps, so this started a run that could not finish."""
    start = time.perf_counter()
    assert cli.main(["ship", str(SHIP_SMALL), "--mode", mode, "--step", "1e-9", "-o",
                     str(tmp_path / "o.csv"), "-q"]) == 2
    assert time.perf_counter() - start < 30.0
    one_line(capsys.readouterr().err, "ridge ship: error: --step (communication steps",
             "communication steps (", "limit 100,000,000 steps", "larger --step",
             "--allow-large")
    assert os.listdir(tmp_path) == []


def test_ship_communication_steps_count_the_smallest_tolerance_step():
    from ridge_cosim.ship_run import run_ship
    from dem_core.config.scene import load_scene
    scene = load_scene(SHIP_SMALL)
    step = 1024 * scene.ship.max_time / (MAX_STEPS / 2)    # fixed: 5e7 steps, allowed
    with pytest.raises(RunLimitError, match="x 1024, the smallest step --tolerance may take"):
        run_ship(scene, SHIP_SMALL_RIDGE, mode="cosim",
                 step=step / 1024, tolerance=0.01)


# ------------------------------------------------------------------ the API
def test_simulation_step_beyond_the_limit_is_refused_before_any_step():
    from dem_core.engine.simulation import Simulation
    sim = Simulation(world())
    with pytest.raises(RunLimitError, match=r"step\(n = 1000000000000\).*limit 100,000,000"):
        sim.step(10**12)
    assert sim.step_count == 0 and sim.time == 0.0
    for bad in (float("inf"), float("nan"), True, "3"):
        with pytest.raises(ValueError, match="n: must be an integer"):
            sim.step(bad)


def test_a_time_step_below_the_floor_is_refused_naming_the_modulus():
    from dem_core.engine.simulation import Simulation
    with pytest.raises(RunLimitError, match=r"sqrt\(m/k\).*below the floor 1e-12 s.*1e\+300 Pa"):
        Simulation(world(young=1e300))
    assert Simulation(world(young=1e300), allow_large=True).dt < 1e-100


def test_scene_sections_built_in_python_keep_the_field_ranges():
    from dem_core.config.scene import load_scene
    from dem_core.config.scene_fields import SceneError
    scene = load_scene(SHIP_SMALL)
    with pytest.raises(SceneError, match=r"ridge\.young_modulus: 1e\+300 is out of range"):
        dataclasses.replace(scene.ridge, young_modulus=1e300)
    with pytest.raises(SceneError, match=r"scene\.gravity"):
        dataclasses.replace(scene.scene, gravity=float("nan"))
    assert dataclasses.replace(scene.ridge, young_modulus=2e6).young_modulus == 2e6


def test_an_integer_beyond_any_float_names_its_field(tmp_path, capsys):
    text = SHIP_SMALL.read_text()
    assert "\nseed = " in text
    bad = tmp_path / "big.toml"
    lines = [("seed = " + "1" + "0" * 400) if line.startswith("seed = ") else line
             for line in text.splitlines()]
    bad.write_text("\n".join(lines) + "\n")
    assert cli.main(["ship", str(bad), "-o", str(tmp_path / "o.csv"), "-q"]) == 2
    one_line(capsys.readouterr().err, "scene.seed: an integer of about 401 digits is out of "
             "range")


# ------------------------------------------------------------------ sweeps
SWEEP = """
[sweep]
name = "many"
base_scene = "{base}"
kind = "punch"

[parameters]
"scene.seed" = {{ start = 0, stop = {stop} }}
"""


@pytest.mark.parametrize("argv, words", [
    (["--numba-threads", "256"], ["--numba-threads: 256 threads per worker, limit",
                                  "cores of this machine", "--allow-large"]),
    (["--workers", "100000"], ["--workers: 100000 worker processes, limit", "--allow-large"]),
])
def test_sweep_workers_and_threads_are_bounded(tmp_path, capsys, argv, words):
    sweep = tmp_path / "s.toml"
    sweep.write_text(SWEEP.format(base=PUNCH_SMALL_SCENE, stop=1))
    assert cli.main(["sweep", str(sweep), "-o", str(tmp_path / "o"), "-q", *argv]) == 2
    one_line(capsys.readouterr().err, "ridge sweep: error: ", *words)
    assert not (tmp_path / "o").exists()


def test_sweep_api_bounds_the_local_cluster(tmp_path):
    from ridge_studies.sweep import load_sweep, run_sweep
    sweep = tmp_path / "s.toml"
    sweep.write_text(SWEEP.format(base=PUNCH_SMALL_SCENE, stop=1))
    with pytest.raises(RunLimitError, match="numba_threads: 10000 threads"):
        run_sweep(load_sweep(sweep), tmp_path / "o", numba_threads=10_000, quiet=True)
    assert not (tmp_path / "o").exists()


def test_a_99999_task_sweep_is_refused_before_its_scenes_are_resolved(tmp_path, capsys):
    sweep = tmp_path / "s.toml"
    sweep.write_text(SWEEP.format(base=PUNCH_SMALL_SCENE, stop=99998))
    start = time.perf_counter()
    assert cli.main(["sweep", str(sweep), "-o", str(tmp_path / "o"), "-q"]) == 2
    assert time.perf_counter() - start < 10.0
    one_line(capsys.readouterr().err, "ridge sweep: error: [parameters]: the product of the "
             "parameters' values: 99,999 tasks, limit 10,000 tasks", "--allow-large")
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ a ship that starts in the ridge
@pytest.mark.parametrize("mode", ["monolithic", "cosim"])
def test_ship_starting_inside_the_ridge_names_the_part_the_depth_and_the_move(tmp_path, capsys,
                                                                            mode):
    """x0 = 0.2 m puts the hull's midbody in the keel at t = 0. Before: monolithic ended in a
    traceback (RuntimeError: component 'ridge' refused the step ...), cosim in "an FMU
    refused the step"; neither named the part or how far to move the ship."""
    text = SHIP_SMALL.read_text()
    assert "\ninitial_position = [-2.30," in text
    scene = tmp_path / "inside.toml"
    scene.write_text(text.replace("\ninitial_position = [-2.30,", "\ninitial_position = [0.2,"))
    assert cli.main(["ship", str(scene), "--ridge",
                     str(SHIP_SMALL_RIDGE), "--force",
                     "--mode", mode, "--max-time", "0.05", "-o", str(tmp_path / "o.csv"),
                     "-q"]) == 2
    line = one_line(capsys.readouterr().err, "ridge ship: error: ship.initial_position = "
                    "(0.2, 0.6, -0.12) m: the hull starts cutting into the ridge: hull part 2 "
                    "('midbody') holds a rubble corner", "m deep; move the ship back at least",
                    "deep overlap")
    import re
    x = float(re.search(r"ship.initial_position x = (-?[0-9.]+) m", line).group(1))
    assert -2.5 < x < -2.0      # the shipped start, -2.30 m, is just short of the rubble
    assert sorted(os.listdir(tmp_path)) == ["inside.toml"]


def test_the_suggested_start_clears_the_rubble():
    from ridge_cosim.ship_run import clearing_retreat, initial_overlap
    from dem_core.io.ridgefile import load_ridge
    from dem_core.config.scene import load_scene
    from models.scene_hull import scene_hull
    scene = load_scene(SHIP_SMALL)
    ridge = load_ridge(SHIP_SMALL_RIDGE)
    hull = scene_hull(scene.ship)
    assert initial_overlap(scene, hull, ridge) is None     # the shipped start
    inside = dataclasses.replace(scene, ship=dataclasses.replace(
        scene.ship, initial_position=(0.2, 0.6, -0.12)))
    back = clearing_retreat(inside, hull, ridge)
    assert initial_overlap(inside, hull, ridge, shift=-back) is None
    assert initial_overlap(inside, hull, ridge, shift=-0.9 * back) is not None


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf"])
def test_ship_max_time_errors_name_the_option(tmp_path, capsys, value):
    """Before: 'end_time: must be a finite number > 0 (s)' (the progress bar's argument)."""
    assert cli.main(["ship", str(SHIP_SMALL), f"--max-time={value}", "-o",
                     str(tmp_path / "o.csv"), "-q"]) == 2
    line = one_line(capsys.readouterr().err, "ridge ship: error: --max-time: must be a finite "
                    "number > 0 s")
    assert "end_time" not in line


# ------------------------------------------------------------------ mismatches
def test_ridge_fmu_refuses_the_ridge_of_another_scene(tmp_path, capsys):
    """Before: `ridge fmu` packed it, rc 0 (the FMU then stepped another scene's ridge)."""
    scene = tmp_path / "ship.toml"
    text = SHIP_SMALL.read_text()
    assert "keel_height = 0.20" in text
    scene.write_text(text.replace("keel_height = 0.20", "keel_height = 0.25"))
    start = time.perf_counter()
    assert cli.main(["fmu", str(scene), "--ridge",
                     str(SHIP_SMALL_RIDGE), "-o",
                     str(tmp_path / "Ridge.fmu")]) == 2
    assert time.perf_counter() - start < 20.0
    one_line(capsys.readouterr().err, "ridge fmu: error: ", "ship_small.npz",
             "ridge.keel_height = 0.2 there, 0.25 here", "--force")
    assert sorted(os.listdir(tmp_path)) == ["ship.toml"]


def test_set_structure_motion_refuses_a_zero_quaternion_and_sets_nothing():
    """Before: the zero quaternion was normalised to NaN and the run went on with a NaN pose."""
    from dem_core.engine.simulation import Simulation
    from dem_core.engine.world import WorldBuilder
    wb = WorldBuilder()
    wb.add_body(box(0.05, 0.05, 0.02), position=(0.0, 0, -0.05), density=900.0,
                young_modulus=1e5, friction=0.5)
    s = wb.add_structure([box(0.1, 0.1, 0.1)], position=(1.0, 0, 0), young_modulus=1e5,
                         friction=0.5)
    sim = Simulation(wb.build())
    before = (sim.world.struct_position[s].copy(), sim.world.struct_quaternion[s].copy())
    with pytest.raises(ValueError, match=r"orientation: a quaternion .* of norm 0 has no rotation"):
        sim.set_structure_motion(s, position=(2.0, 0, 0), orientation=(0, 0, 0, 0))
    assert np.array_equal(sim.world.struct_position[s], before[0])     # nothing half-set
    assert np.array_equal(sim.world.struct_quaternion[s], before[1])
    sim.set_structure_motion(s, orientation=(2.0, 0, 0, 0))
    assert np.allclose(sim.world.struct_quaternion[s], (1, 0, 0, 0))


@pytest.mark.parametrize("edit", ["name", "solid"])
def test_a_duplicated_hull_part_is_refused(tmp_path, edit):
    """Before: the same part listed twice was accepted (its contact force counted twice)."""
    from models.hull import PARTS_FILE, load_hull, write_default_hull
    folder = tmp_path / "hull"
    write_default_hull(folder)
    parts = folder / PARTS_FILE if (folder / PARTS_FILE).is_file() else \
        next(folder.rglob(PARTS_FILE))
    lines = parts.read_text().splitlines()
    rows = [i for i, line in enumerate(lines) if line.strip() and not line.startswith("#")]
    assert len(load_hull(parts.parent).parts) == len(rows)
    copy = lines[rows[1]].split()
    if edit == "name":      # another part under the name of the first
        copy[0] = lines[rows[0]].split()[0]
    else:                   # the second part again under a new name
        copy[0] = "again"
    parts.write_text("\n".join(lines + [" ".join(copy)]) + "\n")
    words = ("has the name of" if edit == "name"
             else r"is the same solid \(same vertices at the same place\) as")
    with pytest.raises(ValueError, match=f"part .* {words} part .* on line"):
        load_hull(parts.parent)


def test_a_sweep_warns_about_ridges_that_ended_at_creation_max_time(tmp_path):
    """Before: a sweep ran on ridges whose creation stopped at creation.max_time (porosity 0.715
    against 0.62) without the warning `ridge build` gives."""
    from ridge_studies.sweep import load_sweep, run_sweep
    from tests.support.scene_blocks import tiny_punch_scene
    TINY = tiny_punch_scene("sweep_tiny")   # creation.max_time 0.6 s: stops before the reversal
    (tmp_path / "tiny.toml").write_text(TINY)
    sweep_file = tmp_path / "one.toml"
    sweep_file.write_text(SWEEP.format(base="tiny.toml", stop=0))
    sweep = load_sweep(sweep_file)
    with pytest.warns(UserWarning, match=r"1 of 1 ridges of the sweep ended short of their "
                      r"target: .*creation.max_time.*keel depth"):
        report = run_sweep(sweep, tmp_path / "out", serial=True, quiet=True, summarize=False)
    assert not report.failed and list(report.short_ridges) == sweep.ridge_keys


# ------------------------------------------------------------------ resource traps
def _counting_reads(monkeypatch):
    from numpy.lib import format as npy_format
    calls = []
    real = npy_format.read_array

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)
    monkeypatch.setattr(npy_format, "read_array", counted)
    return calls


@pytest.mark.parametrize("edit, words", [
    ("extra", "unknown array(s) extra_zeros"),
    ("shape", "array 'density' has shape (7,), expected (N,)"),
    ("bodies", "array 'mass' holds 2,000,000 bodies"),
])
def test_a_ridge_file_is_refused_from_its_directory_before_any_array_is_read(tmp_path,
                                                                            monkeypatch, edit,
                                                                            words):
    """Before: every entry was loaded (a 3.2 MB file with one extra zero array allocated 3.2
    GB) before the names and shapes were checked."""
    from dem_core.io.ridgefile import RidgeFileError, load_ridge
    source = SHIP_SMALL_RIDGE
    with np.load(source, allow_pickle=False) as npz:
        entries = {k: npz[k] for k in npz.files}
    if edit == "extra":
        entries["extra_zeros"] = np.zeros(1000)
    elif edit == "shape":
        entries["density"] = np.ones(7)
    else:
        entries["mass"] = np.ones(2_000_000)
    path = tmp_path / "bad.npz"
    np.savez_compressed(path, **entries)
    calls = _counting_reads(monkeypatch)
    with pytest.raises(RidgeFileError, match=re_escape(words)):
        load_ridge(path)
    assert calls == []
    calls.clear()
    assert load_ridge(source).n_bodies > 0 and calls     # a good file is still read


def re_escape(text):
    import re
    return re.escape(text)


def test_a_checkpoint_is_checked_from_its_directory_before_its_state_is_read(tmp_path,
                                                                            monkeypatch):
    """Before: every entry of a checkpoint was loaded before its format and kind were read."""
    from dem_core.io.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
    path = tmp_path / "state.npz"
    save_checkpoint(path, "punch", "f" * 64, {"x": np.arange(3.0)}, {"steps": np.int64(4)})
    with np.load(path, allow_pickle=False) as npz:
        entries = {k: npz[k] for k in npz.files}
    calls = _counting_reads(monkeypatch)
    odd = tmp_path / "odd.npz"
    np.savez(odd, **entries, extra=np.zeros(10))
    with pytest.raises(CheckpointError, match=r"unexpected entries extra"):
        load_checkpoint(odd, "punch", "f" * 64)
    assert calls == []
    with pytest.raises(CheckpointError, match=r"checkpoint of a 'punch' run, not of a 'ship'"):
        load_checkpoint(path, "ship", "f" * 64)
    assert len(calls) <= 4              # only the header entries were read
    state, run = load_checkpoint(path, "punch", "f" * 64)
    assert np.array_equal(state["x"], np.arange(3.0)) and int(run["steps"]) == 4


# ------------------------------------------------------------------ escapes
@pytest.mark.parametrize("name", ["../../ESCAPED", "a/b", "..", ".hidden", "x\\ny", "c:d"])
def test_a_scene_name_that_is_not_one_file_name_is_refused(tmp_path, capsys, name):
    """Before: scene.name = "../../ESCAPED" made `ridge build --vtk` write outside its folder."""
    import json
    from tests.support.scene_blocks import CLI_TINY_SCENE as SCENE
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    scene = work / "s.toml"
    lines = SCENE.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("name = "))
    lines[i] = f"name = {json.dumps(name)}"
    scene.write_text("\n".join(lines) + "\n")
    assert cli.main(["build", str(scene), "-o", str(work / "r.npz"), "--vtk",
                     str(work / "vtk"), "-q"]) == 2
    one_line(capsys.readouterr().err, "ridge build: error: scene file ", "s.toml': scene.name: ",
             "the name is used in file names")
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "b", "s.toml"]


# ------------------------------------------------------------------ causes in the user's words
def _odd_paths(tmp_path):
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    loop = tmp_path / "loop.toml"
    os.symlink(loop, loop)
    dangling = tmp_path / "dangling.toml"
    os.symlink(tmp_path / "gone.toml", dangling)
    return [(folder, "a folder, not a file"), (fifo, "a named pipe (FIFO), not a regular file"),
            (loop, "a symbolic link loop"), (dangling, "a symbolic link to "),
            (tmp_path / "none.toml", "no such file")]


def test_a_path_that_is_not_a_file_says_what_it_is(tmp_path, capsys):
    """Before: "no such file" for a folder, a FIFO and a symlink loop alike."""
    for path, words in _odd_paths(tmp_path):
        assert cli.main(["ship", str(path), "-o", str(tmp_path / "o.csv"), "-q"]) == 2
        one_line(capsys.readouterr().err, f"scene file {str(path)!r}: {words}")
        assert cli.main(["ship", str(SHIP_SMALL), "--ridge", str(path), "-o",
                         str(tmp_path / "o.csv"), "-q"]) == 2
        one_line(capsys.readouterr().err, f"ridge file {str(path)!r}: {words}")
    assert not (tmp_path / "o.csv").exists()


def test_a_bad_hull_part_is_named_as_a_hull_part_not_as_a_list_index():
    """Before: 'list_of_vertex_arrays[167]: ...' (its index among the ridge's 163 pieces and
    the hull's parts)."""
    from dem_core.io.ridgefile import load_ridge
    from dem_core.config.scene import load_scene
    from fmu_ridge.ridge_element import RidgeForceElement
    from models.hull import Hull, HullPart
    from models.scene_hull import scene_hull
    scene = load_scene(SHIP_SMALL)
    ridge = load_ridge(SHIP_SMALL_RIDGE)
    hull = scene_hull(scene.ship)
    flat = hull.parts[2].vertices.copy()
    flat[:, 1] = 0.0                                   # a part squashed flat
    parts = list(hull.parts)
    parts[2] = HullPart(parts[2].name, flat, parts[2].triangles, file="midbody.obj")
    element = RidgeForceElement.from_scene(scene, ridge, Hull(parts))
    with pytest.raises(ValueError) as caught:
        element.prepare()
    text = str(caught.value)
    assert text.startswith("ship hull part 2 ('midbody', midbody.obj): degenerate"), text
    assert "list_of_vertex_arrays" not in text


def test_world_builder_names_structure_parts_by_default():
    from dem_core.engine.world import WorldBuilder
    wb = WorldBuilder()
    wb.add_body(box(0.05, 0.05, 0.02), position=(0.0, 0, -0.05), density=900.0,
                young_modulus=1e5, friction=0.5)
    flat = box(0.1, 0.1, 0.1)
    flat[:, 2] = 0.0
    wb.add_structure([box(0.1, 0.1, 0.1), flat], position=(1.0, 0, 0), young_modulus=1e5,
                     friction=0.5, name="punch")
    with pytest.raises(ValueError, match=r"^punch part 1: degenerate"):
        wb.build()


def test_the_ridge_fmu_checks_its_ridge_against_its_scene(tmp_path, capsys):
    """Before: a ridge FMU packed with another scene's ridge (or with an edited
    resources/scene.toml) stepped silently."""
    from fmpy.fmi1 import FMICallException
    from fmu_ridge.build import build_ridge_fmu
    from tests.support.fmu_hosts import Ridge
    scene = tmp_path / "ship.toml"
    scene.write_text(SHIP_SMALL.read_text().replace("keel_height = 0.20", "keel_height = 0.25"))
    path = build_ridge_fmu(scene, SHIP_SMALL_RIDGE,
                           tmp_path / "Ridge.fmu")
    capsys.readouterr()
    with pytest.raises(FMICallException):   # at initialisation (fmpy raises at the next call)
        bad = Ridge(path)
        try:
            bad.step(-2.30 + 0.37 * 0.004)
        finally:
            bad.close()
    err = capsys.readouterr()
    text = err.out + err.err
    assert "ridge.keel_height = 0.2 there, 0.25 here" in text and "check_ridge = 0" in text
    fmu = Ridge(path, parameters={"check_ridge": 0})      # what ridge ship --force sets
    try:
        fmu.step(-2.30 + 0.37 * 0.004)
    finally:
        fmu.close()


def test_ridge_ship_force_reaches_the_ridge_fmu(tmp_path):
    """ridge ship --force --mode cosim: the ridge FMU must not refuse what --force accepted."""
    from ridge_cosim.ship_run import run_ship
    from dem_core.config.scene import load_scene
    scene_file = tmp_path / "ship.toml"
    scene_file.write_text(SHIP_SMALL.read_text().replace("keel_height = 0.20",
                                                         "keel_height = 0.25"))
    scene = load_scene(scene_file)
    ridge = SHIP_SMALL_RIDGE
    result = run_ship(scene, ridge, mode="cosim", step=0.01, max_time=0.02, force=True)
    assert len(result.columns["time"]) >= 2


def test_a_full_disk_names_the_outputs(tmp_path, capsys, monkeypatch):
    """Before: '[Errno 28] No space left on device' without the file it was writing."""
    import errno

    import ridge_cli.cmd_rubble as rubble

    def full(args):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(rubble, "run", full)
    out = tmp_path / "r.png"
    assert cli.main(["rubble", "--n", "5", "-o", str(out)]) == 1
    one_line(capsys.readouterr().err, "ridge rubble: error: No space left on device while "
             f"writing -o/--output {out}", "nothing was written; free space and rerun")


def test_a_serialized_fmu_state_is_checked_from_its_directory_before_it_is_read(monkeypatch):
    """Before: every entry of a serialized state was read before it was checked (a few
    compressed MB could expand to GB)."""
    import io

    from models.fmu_catalog import SHIP_COMPONENTS
    from models.fmu_runtime import ComponentSlave

    class Slave(ComponentSlave):
        component_path = SHIP_COMPONENTS[0]
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **{"s.format": np.array("x"), "big": np.zeros(4_000_000)})
    blob = buffer.getvalue()
    assert len(blob) < 100_000
    calls = _counting_reads(monkeypatch)
    state = Slave._fmu_state_from_bytes(blob)
    assert str(state["s.format"]) == "invalid" and calls == []
    assert "its arrays would take 32,000,260 bytes, more than the" in str(state["s.error"])


# ------------------------------------------------------------------ nesting, metadata, paths
DEEP = "a = " + "[" * 900 + "]" * 900 + "\n"      # 1.8 kB; a RecursionError before


def _crafted_ridge(tmp_path, name, change):
    """scenes/ridges/ship_small.npz with its metadata changed by ``change(dict) -> str|dict``
    and the checksum recomputed (a crafted file, not a damaged one)."""
    import json

    from dem_core.io.ridgefile import _checksum
    with np.load(SHIP_SMALL_RIDGE, allow_pickle=False) as npz:
        entries = {k: npz[k] for k in npz.files}
    meta = change(json.loads(str(entries["metadata"])))
    entries["metadata"] = np.array(meta if isinstance(meta, str) else json.dumps(meta))
    entries["checksum"] = np.array(_checksum({k: v for k, v in entries.items()
                                              if k != "checksum"}))
    path = tmp_path / name
    with open(path, "wb") as fh:
        np.savez(fh, **entries)
    return path


def test_deep_nesting_crafted_metadata_and_tilde_user_paths_are_one_line(tmp_path, capsys):
    """Before: a TOML nested 900 deep gave a RecursionError traceback in scenes and sweep
    files, JSON metadata the same in ridge files; scene_settings = {"ridge": 5} an
    AttributeError; ~nosuchuser/... a RuntimeError ('Could not determine home directory')."""
    import json

    from dem_core.io.ridgefile import RidgeFileError, load_ridge
    from dem_core.config.scene import SceneError, load_scene
    from ridge_studies.sweep import SweepError, load_sweep
    deep = tmp_path / "deep.toml"
    deep.write_text(DEEP)
    with pytest.raises(SceneError, match=r"deep.toml'.*nested more than 32 deep"):
        load_scene(deep)
    assert cli.main(["build", str(deep), "-o", str(tmp_path / "r.npz")]) == 2
    one_line(capsys.readouterr().err, "ridge build: error: scene file", "deep.toml",
             "nested more than 32 deep")
    with pytest.raises(SweepError, match=r"sweep file .*deep.toml'.*nested more than 32"):
        load_sweep(deep)
    assert cli.main(["sweep", str(deep), "-o", str(tmp_path / "out")]) == 2
    one_line(capsys.readouterr().err, "ridge sweep: error: sweep file", "nested more than 32")
    # 40 deep: parsed, refused by the depth bound (a sweep's parameters table too)
    middle = tmp_path / "middle.toml"
    middle.write_text('[sweep]\nbase_scene = "x.toml"\n[parameters]\n"scene.seed" = '
                      + "[" * 40 + "1" + "]" * 40 + "\n")
    with pytest.raises(SweepError, match="nested more than 32 deep"):
        load_sweep(middle)

    ridges = {
        "deep.npz": (lambda m: json.dumps(m)[:-1] + ', "x": ' + "[" * 900 + "]" * 900 + "}",
                     "metadata: arrays and tables nested more than 32 deep"),
        "settings.npz": (lambda m: {**m, "scene_settings": {"ridge": 5}},
                         "metadata 'scene_settings.ridge' must be a table"),
        "creation.npz": (lambda m: {**m, "creation": {**m["creation"], "keel_depth": "deep"}},
                         "metadata 'creation.keel_depth' must be a number"),
        "seed.npz": (lambda m: {**m, "seed": [1]}, "metadata 'seed' must be an integer"),
    }
    for name, (change, words) in ridges.items():
        path = _crafted_ridge(tmp_path, name, change)
        with pytest.raises(RidgeFileError) as err:
            load_ridge(path)
        assert str(path) in str(err.value) and words in str(err.value), err.value
        assert cli.main(["ship", str(SHIP_SMALL), "--ridge", str(path), "--max-time", "0.01",
                         "-o", str(tmp_path / "o.csv")]) == 2
        one_line(capsys.readouterr().err, "ridge ship: error: ridge file", name, words)
    assert load_ridge(_crafted_ridge(tmp_path, "same.npz", lambda m: m)).n_bodies > 0

    tilde = tmp_path / "tilde.toml"
    tilde.write_text(SHIP_SMALL.read_text().replace(
        "[ship]\n", '[ship]\nopen_water_curve = "~nosuchuser/c.csv"\n', 1))
    with pytest.raises(SceneError, match=r"ship.open_water_curve.*'~nosuchuser/c.csv'.*no user "
                                         r"'nosuchuser'"):
        load_scene(tilde)
    sweep = tmp_path / "tilde_sweep.toml"
    sweep.write_text('[sweep]\nbase_scene = "~nosuchuser/x.toml"\nkind = "punch"\n')
    assert cli.main(["sweep", str(sweep), "-o", str(tmp_path / "out")]) == 2
    one_line(capsys.readouterr().err, "ridge sweep: error:", "sweep.base_scene",
             "no user 'nosuchuser'")
    sweep.write_text(f'[sweep]\nbase_scene = "{tilde.with_name("ok.toml")}"\nkind = "ship"\n'
                     '[parameters]\n"ship.open_water_curve" = ["~nosuchuser/c.csv"]\n')
    tilde.with_name("ok.toml").write_text(SHIP_SMALL.read_text())
    with pytest.raises(SweepError, match=r"parameters.ship.open_water_curve: .*no user"):
        load_sweep(sweep)


def test_a_damaged_or_non_numeric_sweep_result_is_named_and_the_task_runs_again(tmp_path):
    """Before: a corrupt result.json counted as done (and the summary failed on it for good);
    a non-numeric output gave a TypeError in the summary."""
    import json

    from ridge_studies.summary import summarize
    from ridge_studies.sweep import load_sweep, run_dir, run_sweep, task_done
    from tests.support.scene_blocks import tiny_punch_scene
    TINY = tiny_punch_scene("sweep_tiny")
    (tmp_path / "tiny.toml").write_text(TINY)
    sweep_file = tmp_path / "one.toml"
    sweep_file.write_text(SWEEP.format(base="tiny.toml", stop=0))
    sweep = load_sweep(sweep_file)
    out = tmp_path / "out"
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")      # the short ridge's warning
        first = run_sweep(sweep, out, serial=True, quiet=True, summarize=False)
    key = sweep.tasks[0].key
    result = run_dir(out, key) / "result.json"
    assert first.ran == 1 and task_done(out, key)
    good = json.loads(result.read_text())
    peak = good["outputs"]["peak_resistance"]
    assert isinstance(peak, float)
    damages = {"truncated": result.read_text()[:40],
               "non-numeric": json.dumps({**good, "outputs": {**good["outputs"],
                                                             "peak_resistance": "big"}})}
    for what, text in damages.items():
        result.write_text(text)
        assert not task_done(out, key), what
        with pytest.warns(UserWarning, match=rf"task {key}: .*result.json is damaged .*; the task "
                                             r"runs again") as caught:
            again = run_sweep(sweep, out, serial=True, quiet=True, summarize=False)
        assert any(("not a number" in str(w.message)) == (what == "non-numeric")
                   for w in caught)
        assert again.ran == 1 and again.skipped == 0 and not again.failed, what
        assert task_done(out, key)
        assert json.loads(result.read_text())["outputs"]["peak_resistance"] == peak
        assert [p.name for p in (out / "runs").iterdir()] == [key]
    summarize(out)


# ------------------------------------------------------------------ found by benchmarks/fuzz_scenes.py
def test_a_scene_path_field_that_is_not_a_file_is_named_when_the_scene_is_read(tmp_path):
    """Before: a folder or a FIFO as ship.open_water_curve / ship.propeller.curve passed the
    'exists' check (a FIFO blocks the reader for ever; a folder: 'curve_csv: file ... does not
    exist', or nothing at all where the field is not read), and a name over 255 bytes gave an
    OSError (exit 1). (ship.hull may be a folder: its parts.)"""
    from dem_core.config.scene import SceneError, load_scene
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    long_name = tmp_path / ("x" * 300 + ".csv")
    text = SHIP_SMALL.read_text()
    cases = [("[ship]\n", "open_water_curve", folder, "ship.open_water_curve", "a folder"),
             ("[ship]\n", "open_water_curve", fifo, "ship.open_water_curve", "a named pipe"),
             ("[ship.propeller]\n", "curve", folder, "ship.propeller.curve", "a folder"),
             ("[ship.propeller]\n", "curve", fifo, "ship.propeller.curve", "a named pipe"),
             ("[ship]\n", "open_water_curve", long_name, "ship.open_water_curve",
              "the path is too long"),
             ("[ship]\n", "hull", fifo, "ship.hull", "a named pipe")]
    for header, key, path, field, words in cases:
        scene = tmp_path / "s.toml"
        lines = [line for line in text.splitlines() if not line.startswith(f"{key} = ")]
        body = "\n".join(lines) + "\n"
        scene.write_text(body.replace(header, f"{header}{key} = {str(path)!r}\n", 1))
        with pytest.raises(SceneError) as caught:
            load_scene(scene)
        assert field in str(caught.value) and words in str(caught.value), caught.value


def test_an_output_that_is_a_fifo_or_a_link_loop_is_refused_and_kept(tmp_path, capsys):
    """Before: `-o pipe.csv` (a named pipe) or a symbolic-link loop ran and the finished CSV
    was moved over it (rc 0)."""
    fifo, loop = tmp_path / "pipe.csv", tmp_path / "loop.csv"
    os.mkfifo(fifo)
    os.symlink(loop, loop)
    for path, words in ((fifo, "is a named pipe (FIFO)"), (loop, "is a symbolic link loop")):
        assert cli.main(["ship", str(SHIP_SMALL), "--max-time", "0.01", "-o", str(path),
                         "-q"]) == 2
        one_line(capsys.readouterr().err, f"ridge ship: error: -o/--output: {str(path)!r} "
                 f"{words}")
    import stat
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and os.readlink(loop) == str(loop)
    assert sorted(os.listdir(tmp_path)) == ["loop.csv", "pipe.csv"]


def test_an_input_path_too_long_for_the_file_system_is_invalid_input(tmp_path, capsys):
    """Before: '[Errno 36] File name too long' with exit 1 (a run that could not go on)."""
    path = tmp_path / ("x" * 300 + ".toml")
    assert cli.main(["build", str(path), "-o", str(tmp_path / "r.npz"), "-q"]) == 2
    one_line(capsys.readouterr().err, "ridge build: error: ", str(path),
             "the path is too long")


def test_inspect_plot_that_is_a_fifo_or_a_link_loop_is_refused_and_kept(tmp_path, capsys):
    """Before: `ridge inspect R.npz --plot pipe.png` (a named pipe, or a symbolic-link loop)
    measured the ridge and moved the PNG over it (rc 0)."""
    fifo, loop = tmp_path / "pipe.png", tmp_path / "loop.png"
    os.mkfifo(fifo)
    os.symlink(loop, loop)
    ridge = SHIP_SMALL_RIDGE
    for path, words in ((fifo, "is a named pipe (FIFO)"), (loop, "is a symbolic link loop")):
        assert cli.main(["inspect", str(ridge), "--plot", str(path)]) == 2
        one_line(capsys.readouterr().err, f"ridge inspect: error: --plot: {str(path)!r} {words}")
    assert sorted(os.listdir(tmp_path)) == ["loop.png", "pipe.png"]


def test_an_open_water_curve_without_its_effect_is_refused(tmp_path):
    """Before: ship.open_water_curve was accepted, and never read, in a scene whose effects do
    not list open_water_resistance (found by benchmarks/fuzz_scenes.py, class fields)."""
    from dem_core.config.scene import SceneError, load_scene
    curve = tmp_path / "c.csv"
    curve.write_text("speed,resistance\n0,0\n1,10\n2,40\n")
    text = SHIP_SMALL.read_text()
    assert "open_water_resistance" not in text
    scene = tmp_path / "s.toml"
    scene.write_text(text.replace("[ship]\n", f"[ship]\nopen_water_curve = {str(curve)!r}\n", 1))
    with pytest.raises(SceneError, match=r"ship.open_water_curve: .*has no effect: scene.effects "
                                         r"does not list open_water_resistance"):
        load_scene(scene)
    scene.write_text(scene.read_text().replace('"hydrostatics"]',
                                               '"hydrostatics", "open_water_resistance"]'))
    assert load_scene(scene).ship.open_water_curve == curve.resolve()


def test_a_sweep_over_the_hard_task_limit_says_the_limit_and_the_mend(tmp_path):
    """A plan of more tasks than one sweep holds (100 000: --allow-large lifts only the 10 000
    of dem_core.engine.limits) is refused in one line that names the count, the limit, that
    --allow-large does not lift it, and the mend; nothing is written."""
    from ridge_studies.sweep import SweepError, load_sweep
    base = PUNCH_SMALL_SCENE
    sweep = tmp_path / "huge.toml"
    sweep.write_text(f'[sweep]\nbase_scene = "{base}"\nkind = "punch"\n[parameters]\n'
                     '"scene.seed" = { start = 0, stop = 999 }\n'
                     '"punch.speed" = { start = 0.001, stop = 0.101, num = 101 }\n')
    with pytest.raises(SweepError) as info:
        load_sweep(sweep, allow_large=True)
    message = str(info.value)
    assert "101,000 tasks" in message and "100,000" in message and "--allow-large does not" in \
        message and "split it" in message and "\n" not in message
    assert sorted(p.name for p in tmp_path.iterdir()) == ["huge.toml"]
