"""Hostile input and faults (issue 19): no crash, no silent nonsense, nothing lost.

One test (or parametrised group) per item of the issue: every CLI case asserts the exit status,
the one-line message (no "Traceback") and that no output or temporary file is left. The cases
that crashed the process (out-of-bounds writes) run in subprocesses, one of them with
NUMBA_BOUNDSCHECK=1 (its kernels compiled with bounds checks into a cache of their own under
.pytest_cache, so later sessions load them)."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from dem_core.engine.errors import SimulationError
from dem_core.io.ridgefile import load_ridge, save_ridge
from dem_core.engine.simulation import Simulation, SimulationParameters
from dem_core.engine.world import WorldBuilder
from ridge_cli import main as cli
from tests.support.scene_blocks import CLI_TINY_SCENE as SCENE
from tests.support.shipped import REPO_ROOT, SHIP_SMALL_SCENE, SHIP_SMALL_RIDGE



def box(a, b, c):
    return np.array([[x, y, z] for x in (-a / 2, a / 2) for y in (-b / 2, b / 2)
                     for z in (-c / 2, c / 2)])


def one_line_error(err: str, *words) -> str:
    """The stderr of a refused command: exactly one line, no traceback, naming ``words``."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err, err
    assert len(lines) == 1, err
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def edited_ridge(ridge_file, path, edit):
    """A copy of the ridge file with ``edit(arrays)`` applied, saved with a valid checksum."""
    ridge = load_ridge(ridge_file)
    arrays = {k: np.array(v) for k, v in ridge.arrays.items()}
    edit(arrays)
    save_ridge(path, arrays, ridge.metadata)
    return path


def run_cli(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "ridge_cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, **(env or {})), cwd=REPO_ROOT)


# ------------------------------------------------------------ 1. no out-of-bounds write
BOUNDS_SCRIPT = textwrap.dedent("""
    import numpy as np
    from dem_core.engine.broadphase import brute_force_pairs, grid_pairs
    from dem_core.engine.errors import SimulationError
    from dem_core.engine.simulation import Simulation, SimulationParameters
    from dem_core.engine.world import WorldBuilder
    rng = np.random.default_rng(1)
    base = rng.uniform(0, 1, (60, 3))
    aabb = np.hstack([base, base + 0.05])
    passive = np.zeros(60, dtype=np.bool_)
    for bad in (1e17, 1e300, -1e308, np.inf, -np.inf, np.nan):
        a = aabb.copy()
        a[7, [2, 5]] = (bad, bad)
        a[9, [0, 3]] = (-1e308, 1e308)
        pa, pb = grid_pairs(a, passive)
        qa, qb = brute_force_pairs(a, passive)
        assert np.array_equal(pa, qa) and np.array_equal(pb, qb), bad
    print("grid_pairs exact")
    box = np.array([[x, y, z] for x in (-.025, .025) for y in (-.025, .025) for z in (-.01, .01)])
    wb = WorldBuilder()
    for i in range(200):
        z = 1e17 if i == 17 else -0.05 - 0.06 * (i // 20)
        wb.add_body(box, position=((i % 20) * 0.06, 0, z), density=900, young_modulus=1e5,
                    friction=0.5, is_rubble=True)
    try:
        Simulation(wb.build(), SimulationParameters()).step(2)
    except SimulationError as exc:
        print(exc)
""")


def test_far_body_is_refused_and_no_kernel_writes_out_of_bounds(request):
    """Issue 19 §1: one of 200 boxes at z = 1e17 m crashed the process (grid_pairs' cell grid
    sized from the AABBs). Now the grid is capped and clamped (exact pairs for any AABB values,
    NaN and inf included) and the body is refused, named with its position; clean under
    NUMBA_BOUNDSCHECK=1."""
    cache = request.config.cache.mkdir("numba-boundscheck")
    run = subprocess.run([sys.executable, "-c", BOUNDS_SCRIPT], capture_output=True, text=True,
                         timeout=300, env=dict(os.environ, NUMBA_BOUNDSCHECK="1",
                                               NUMBA_CACHE_DIR=str(cache)))
    assert run.returncode == 0, run.stderr[-2000:]
    out = run.stdout.splitlines()
    assert out[0] == "grid_pairs exact"
    assert out[1].startswith("particle 17 at t = 0 s: outside the scene domain")
    assert "(1.02, 0, 1e+17) m" in out[1] or "1e+17) m" in out[1]


@pytest.mark.parametrize("edit, cause", [
    (lambda a: a["velocity"].__setitem__(3, (0.0, 0.0, 1e6)), "outside the scene domain"),
    (lambda a: a["position"].__setitem__(3, (0.0, 0.0, 1e17)), "outside the scene domain"),
])
def test_ridge_file_with_a_wild_piece_stops_cleanly(tiny_punch_ridge_file, tiny_punch_scene_file,
                                                    tmp_path, edit, cause):
    """A ridge file with a valid checksum and one piece at 1e6 m/s (or 1e17 m away) through
    `ridge punch`: LLVM assertion (rc 134) or segfault (rc 139) before; now one line naming the
    piece, exit 1."""
    bad = edited_ridge(tiny_punch_ridge_file, tmp_path / "wild.npz", edit)
    out = tmp_path / "o.csv"
    run = run_cli("punch", tiny_punch_scene_file, "--ridge", bad, "-o", out, "-q")
    assert run.returncode == 1, (run.returncode, run.stderr[-2000:])
    one_line_error(run.stderr, "ridge punch: error: particle 3 at t = ", cause)
    assert listing(tmp_path) == ["wild.npz"]


# ------------------------------------------------------------ 2. stable drag, energy guard
@pytest.mark.parametrize("speed", [1e3, 1e6])
def test_drag_only_removes_kinetic_energy(speed):
    """A submerged block at 1000 m/s left one explicit step at 4318 m/s (quadratic drag
    overshoot). The capped drag stops it within a step and never reverses or grows it."""
    wb = WorldBuilder()
    wb.add_body(box(0.1, 0.1, 0.02), position=(0, 0, -1), density=900.0, young_modulus=1e5,
                friction=0.5, velocity=(speed, 0.0, 0.0), angular_velocity=(0.0, 0.0, 1e3))
    sim = Simulation(wb.build(), SimulationParameters(dt=1e-3, domain_radius=1e7),
                     effects=("gravity", "buoyancy", "drag"))
    energy = sim.kinetic_energy()
    vx, spin = [speed], [1e3]
    for _ in range(5):
        sim.step(1)
        vx.append(float(sim.world.velocity[0, 0]))
        spin.append(float(np.linalg.norm(sim.world.omega_body[0])))
    assert vx[1] <= 0.25 * speed        # the capped drag: at most stopped, within the step
    assert np.all(np.diff(vx) <= 0) and min(vx) >= 0.0       # slowed down, never reversed
    assert np.all(np.diff(spin) < 0)                          # the spin decays too
    assert sim.kinetic_energy() < 1e-3 * energy


def test_drag_below_the_cap_is_the_explicit_force_bit_for_bit():
    """Normal runs: the capped kernel gives exactly the explicit eq. 16 force."""
    from dem_core.engine import forces as fk
    rng = np.random.default_rng(3)
    n = 50
    bodies = np.arange(n, dtype=np.int64)
    vel = rng.normal(0.0, 0.3, (n, 3))
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1)[:, None]
    omega = rng.normal(0.0, 2.0, (n, 3))
    area = rng.uniform(1e-3, 1e-2, n)
    radius = rng.uniform(0.02, 0.05, n)
    volume = rng.uniform(1e-5, 1e-4, n)
    sub = volume * rng.uniform(0.0, 1.0, n)
    inv_mass = 1.0 / (900.0 * volume)
    inertia = (900.0 * volume * radius ** 2)[:, None] * np.ones(3)
    force, torque = np.zeros((n, 3)), np.zeros((n, 3))
    state = fk.BodyArrays(np.zeros((n, 3)), vel, quat, omega, inv_mass, np.zeros(n),
                          np.zeros(n), radius)
    fk.drag_kernel(bodies, 1000.0, 2.0, area, volume, sub, inertia, state, 1e-4, force, torque)
    coef = 0.5 * 1000.0 * 2.0 * area * (sub / volume)
    speed = np.sqrt(np.sum(vel ** 2, axis=1))
    np.testing.assert_array_equal(force, -((coef * speed)[:, None] * vel))


def test_stiff_deep_initial_overlap_stops_on_the_speed_guard():
    """40 % initial overlap at Y = 1 GPa ejected pieces at 350 m/s with no error."""
    wb = WorldBuilder()
    for x in (0.0, 0.06):
        wb.add_body(box(0.1, 0.1, 0.02), position=(x, 0, -0.5), density=900.0,
                    young_modulus=1e9, friction=0.5)
    sim = Simulation(wb.build(), SimulationParameters(),
                     effects=("gravity", "buoyancy", "drag", "damping"))
    with pytest.raises(SimulationError, match=r"speed beyond the loads \(\d+(\.\d+)? m/s, "
                                              r"limit \d+(\.\d+)? m/s"):
        sim.step(2000)


def test_explicit_time_step_beyond_the_stability_limit_is_refused():
    """dt = 1.0 threw a pile through its floor (123 m); a step beyond sqrt(m/k) is refused."""
    wb = WorldBuilder()
    wb.add_body(box(0.1, 0.1, 0.02), position=(0, 0, -0.05), density=900.0, young_modulus=1e5,
                friction=0.5)
    wb.add_plane(normal=(0, 0, 1), point=(0, 0, -0.2), young_modulus=1e5, friction=0.5)
    with pytest.raises(ValueError, match=r"dt: 1 s exceeds the stability limit sqrt\(m/k\)"):
        Simulation(wb.build(), SimulationParameters(dt=1.0))


# ------------------------------------------------------------ 3. messages, not tracebacks
def test_simulation_error_in_the_cli_is_one_line(tiny_punch_ridge_file, tiny_punch_scene_file,
                                                 tmp_path, capsys):
    """A ridge file with two pieces stacked on one another: deep overlap, one line, exit 1."""
    def stack(a):
        a["position"][5] = a["position"][4]
        a["quaternion"][5] = a["quaternion"][4]
    bad = edited_ridge(tiny_punch_ridge_file, tmp_path / "stacked.npz", stack)
    assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge", str(bad), "-o",
                     str(tmp_path / "o.csv"), "-q", "--force"]) == 1
    one_line_error(capsys.readouterr().err, "ridge punch: error: particle ", "deep overlap")
    assert listing(tmp_path) == ["stacked.npz"]


def test_arithmetic_error_is_one_line(tiny_punch_scene_file, tmp_path, capsys, monkeypatch):
    """Whatever arithmetic a scene still manages to break (ZeroDivisionError at
    ice_density = 1e-300 before the ranges): one line, exit 2."""
    import dem_core.ridge.builder as rb

    def divide(*args, **kwargs):
        return 1.0 / 0.0
    monkeypatch.setattr(rb, "build_ridge", divide)
    assert cli.main(["build", str(tiny_punch_scene_file), "-o", str(tmp_path / "r.npz"), "-q"]) == 2
    one_line_error(capsys.readouterr().err, "ridge build: error: ", "ZeroDivisionError",
                   "magnitudes")
    assert listing(tmp_path) == []


@pytest.mark.parametrize("target, option", [
    ("a_folder", "-o/--output"),            # a directory where the CSV goes
    ("a_file/o.csv", "-o/--output"),        # a path under a file
    ("/proc/ridge-test/o.csv", "-o/--output"),   # nowhere to write (root included)
    ("plot:/proc/ridge-test.png", "--plot"),
])
def test_bad_output_paths_are_refused_before_the_run(tiny_punch_ridge_file, tiny_punch_scene_file,
                                                     tmp_path, capsys, target, option):
    (tmp_path / "a_folder").mkdir()
    (tmp_path / "a_file").write_text("x")
    args = ["punch", str(tiny_punch_scene_file), "--ridge", str(tiny_punch_ridge_file), "-q"]
    if target.startswith("plot:"):
        args += ["-o", str(tmp_path / "o.csv"), "--plot", target[5:]]
    else:
        args += ["-o", target if target.startswith("/") else str(tmp_path / target)]
    start = time.perf_counter()
    assert cli.main(args) == 2
    assert time.perf_counter() - start < 1.0          # refused before any simulation
    one_line_error(capsys.readouterr().err, "ridge punch: error: ", option)
    assert listing(tmp_path) == ["a_file", "a_folder"]


def test_interrupt_saves_the_checkpoint_and_a_copied_scene_continues_it(
        tiny_punch_ridge_file, tiny_punch_scene_file, tmp_path, capsys, monkeypatch):
    """Ctrl-C (taken at the next output row): checkpoint saved, one line, exit 130, no CSV.
    Issue 19 §8: a byte-identical copy of the scene elsewhere continues that checkpoint (the
    fingerprint is the content, not the path), bit for bit the uninterrupted run."""
    import dem_core.engine.limits as limits
    reference = tmp_path / "ref" / "o.csv"
    assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge", str(tiny_punch_ridge_file),
                     "-o", str(reference), "-q"]) == 0
    calls = {"n": 0}

    def after_three_rows():
        calls["n"] += 1
        return calls["n"] >= 3
    monkeypatch.setattr(limits, "interrupt_requested", after_three_rows)
    work = tmp_path / "run"
    work.mkdir()
    ckpt, out = work / "state.npz", work / "o.csv"
    args = ["--ridge", str(tiny_punch_ridge_file), "-o", str(out), "-q", "--checkpoint", str(ckpt)]
    assert cli.main(["punch", str(tiny_punch_scene_file), *args]) == 130
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert err.startswith("ridge punch: interrupted at t = ") and str(ckpt) in err
    assert listing(work) == ["state.npz"]
    monkeypatch.setattr(limits, "interrupt_requested", lambda: False)
    copy = tmp_path / "elsewhere" / "copy.toml"
    copy.parent.mkdir()
    shutil.copyfile(tiny_punch_scene_file, copy)
    assert cli.main(["punch", str(copy), *args]) == 0
    assert listing(work) == ["o.csv"]
    assert out.read_text() == reference.read_text()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_real_ctrl_c_exits_130_with_one_line_and_the_checkpoint(tiny_punch_scene_file, tmp_path,
                                                                sig):
    """SIGINT to a running `ridge build --checkpoint`: exit 130, one line saying where the state
    is, no ridge file, no temporary file; SIGTERM (schedulers, `timeout`, `docker stop`) the
    same with exit 143 (before: rc -15, no message, the checkpoint of the last interval).
    SIGKILL: no file but the checkpoint either (the outputs' temporaries are only created when
    they are written, at the end)."""
    slow = tmp_path / "slow.toml"
    slow.write_text(tiny_punch_scene_file.read_text().replace("max_time = 0.6", "max_time = 30.0"))
    ckpt = tmp_path / "state.npz"
    proc = subprocess.Popen([sys.executable, "-m", "ridge_cli", "build", str(slow), "-o",
                             str(tmp_path / "r.npz"), "-q", "--checkpoint", str(ckpt),
                             "--checkpoint-every", "0.0001"], stderr=subprocess.PIPE, text=True,
                            cwd=REPO_ROOT)
    deadline = time.time() + 60
    while not ckpt.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(sig)
    err = proc.communicate(timeout=60)[1]
    if sig != signal.SIGKILL:
        assert proc.returncode == 128 + sig, err
        said = "interrupted" if sig == signal.SIGINT else "terminated (SIGTERM)"
        one_line_error(err, f"ridge build: {said} at t = ", "state saved to the checkpoint")
        assert listing(tmp_path) == ["slow.toml", "state.npz"]
        with np.load(ckpt, allow_pickle=False) as data:
            assert str(data["kind"]) == "ridge build"
    else:
        assert proc.returncode == -signal.SIGKILL
        # a kill during a checkpoint write may leave that write's temporary (it cannot be
        # caught); the checkpoint itself is whole, and the next save removes the temporary
        files = listing(tmp_path)
        stale = [name for name in files if name.startswith(".state.npz.")]
        assert [name for name in files if name not in stale] == ["slow.toml", "state.npz"]
        with np.load(ckpt, allow_pickle=False) as data:
            assert str(data["kind"]) == "ridge build"
        from dem_core.io.checkpoint import remove_stale_temporaries
        assert sorted(p.name for p in remove_stale_temporaries(ckpt)) == sorted(stale)
        assert listing(tmp_path) == ["slow.toml", "state.npz"]


def test_the_next_checkpoint_save_removes_a_killed_writers_temporary(tmp_path):
    from dem_core.io.checkpoint import load_checkpoint, save_checkpoint
    path = tmp_path / "state.npz"
    (tmp_path / ".state.npz.k1ll3d.npz").write_bytes(b"half a checkpoint")
    (tmp_path / ".other.npz.k1ll3d.npz").write_bytes(b"not ours")
    save_checkpoint(path, "punch", "f" * 64, {"x": np.arange(3.0)}, {"steps": np.int64(4)})
    assert listing(tmp_path) == [".other.npz.k1ll3d.npz", "state.npz"]
    state, run = load_checkpoint(path, "punch", "f" * 64)
    assert np.array_equal(state["x"], np.arange(3.0)) and int(run["steps"]) == 4


# ------------------------------------------------------------ 4. runs that cannot finish
@pytest.mark.parametrize("edits, words", [
    ([("max_time = 0.6", "max_time = 1e6")],
     ["e+09 time steps (1e+06 s simulated at dt = ", "limit 100,000,000 steps",
      "--allow-large"]),
    ([("width_waterline = 0.50", "width_waterline = 500.0"),
      ("keel_width = 0.35", "keel_width = 400.0"), ("length = 0.25", "length = 1e4")],
     ["rubble pieces, limit 1,000,000 pieces", "--allow-large"]),
])
def test_runs_that_cannot_finish_are_refused_before_allocating(tmp_path, capsys, edits, words):
    bad = tmp_path / "big.toml"
    text = SCENE
    for edit in edits:
        text = text.replace(*edit)
    bad.write_text(text)
    start = time.perf_counter()
    assert cli.main(["build", str(bad), "-o", str(tmp_path / "r.npz"), "-q"]) == 2
    assert time.perf_counter() - start < 20.0
    one_line_error(capsys.readouterr().err, "ridge build: error: ", *words)
    assert listing(tmp_path) == ["big.toml"]


def test_rubble_count_beyond_the_limit_is_refused(tmp_path, capsys):
    assert cli.main(["rubble", "--n", "1000000000", "-o", str(tmp_path / "r.png")]) == 2
    one_line_error(capsys.readouterr().err, "ridge rubble: error: ", "1e+09 rubble pieces",
                   "--allow-large")
    assert listing(tmp_path) == []


def test_sliver_cutting_the_time_step_is_named():
    from dem_core.engine.limits import time_step_sliver
    from dem_core.ridge.builder import TimeStepWarning, warn_sliver
    wb = WorldBuilder()
    for i in range(5):
        wb.add_body(box(0.05, 0.05, 0.02), position=(0.1 * i, 0, -0.05), density=900.0,
                    young_modulus=1e5, friction=0.5)
    wb.add_body(box(1e-4, 1e-4, 1e-4), position=(0.6, 0, -0.05), density=900.0,
                young_modulus=1e5, friction=0.5)
    sim = Simulation(wb.build(), SimulationParameters())
    body, dt_body, median = time_step_sliver(sim)
    assert body == 5 and median / dt_body > 100
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warn_sliver(sim)
    assert len(caught) == 1 and caught[0].category is TimeStepWarning
    assert str(caught[0].message).startswith("piece 5 (volume 1e-12 m^3) limits the time step")


# ------------------------------------------------------------ 5. nonsense results
@pytest.mark.parametrize("edit, field", [
    (("young_modulus = 90900.0", "young_modulus = 1e-300"), "ridge.young_modulus"),
    (("young_modulus = 90900.0", "young_modulus = 1e300"), "ridge.young_modulus"),
    (("ice_density = 900.0", "ice_density = 1e-300"), "ridge.ice_density"),
    (("friction_coefficient = 1.0", "friction_coefficient = 1e12"),
     "ridge.friction_coefficient"),
    (("[ridge]", "[ridge]\ncenter_x = 1e300"), "ridge.center_x"),
    (("kind = \"punch\"", "kind = \"punch\"\ngravity = 1e12"), "scene.gravity"),
    (("plane_speed = 0.05", "plane_speed = 1e9"), "creation.plane_speed"),
])
def test_out_of_range_values_are_refused_naming_the_field(tmp_path, capsys, edit, field):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENE.replace(*edit))
    assert cli.main(["build", str(bad), "-o", str(tmp_path / "r.npz"), "-q"]) == 2
    one_line_error(capsys.readouterr().err, "ridge build: error: ", field, "out of range")
    assert listing(tmp_path) == ["bad.toml"]


def test_short_build_exits_nonzero_and_a_rerun_accepting_it_finishes(tiny_punch_scene_file,
                                                                     tiny_punch_ridge_file,
                                                                    tmp_path, capsys):
    out, ckpt = tmp_path / "r.npz", tmp_path / "state.npz"
    args = ["build", str(tiny_punch_scene_file), "-o", str(out), "-q", "--checkpoint", str(ckpt)]
    assert cli.main(args) == 1
    one_line_error(capsys.readouterr().err, "ridge build: error: the creation ended short of "
                   "its target", "creation.max_time", "--allow-short")
    assert listing(tmp_path) == ["state.npz"]          # the final state, nothing else
    assert cli.main(args + ["--allow-short"]) == 0
    assert listing(tmp_path) == ["r.npz"]
    a, b = load_ridge(out), load_ridge(tiny_punch_ridge_file)
    for name in b.arrays:
        np.testing.assert_array_equal(a.arrays[name], b.arrays[name], err_msg=name)


def test_non_finite_ridge_statistics_are_refused(tiny_punch_scene_file, tmp_path, capsys,
                                                 monkeypatch):
    import dem_core.ridge.creation as rc      # where the creation measures its profile
    real = rc.ridge_profile_statistics

    def nan_porosity(*args, **kwargs):
        return dict(real(*args, **kwargs), porosity=float("nan"))
    monkeypatch.setattr(rc, "ridge_profile_statistics", nan_porosity)
    assert cli.main(["build", str(tiny_punch_scene_file), "-o", str(tmp_path / "r.npz"), "-q",
                     "--allow-short"]) == 1
    one_line_error(capsys.readouterr().err, "ridge build: error: ", "non-finite ridge "
                   "statistics", "porosity = nan")
    assert listing(tmp_path) == []


# ------------------------------------------------------------ 6. wrong ridge for the scene
@pytest.mark.parametrize("edit, words", [
    (("keel_height = 0.08", "keel_height = 0.09"),
     ["of scene 'cli_tiny', whose ridge differs from scene 'other'",
      "ridge.keel_height = 0.08 there, 0.09 here", "--force"]),
    (("facet_count = 12", "facet_count = 12\nposition_x = 40.0"),
     ["is nowhere near the punch of scene 'other'", "punch axis is at x = 40 m", "--force"]),
])
def test_ridge_file_for_another_scene_is_refused_unless_forced(tiny_punch_ridge_file, tmp_path,
                                                               capsys, edit, words):
    other = tmp_path / "other.toml"
    other.write_text(SCENE.replace('name = "cli_tiny"', 'name = "other"').replace(*edit))
    out = tmp_path / "o.csv"
    assert cli.main(["punch", str(other), "--ridge", str(tiny_punch_ridge_file), "-o", str(out),
                     "-q"]) == 2
    one_line_error(capsys.readouterr().err, "ridge punch: error: ", *words)
    assert listing(tmp_path) == ["other.toml"]
    if "position_x" not in edit[1]:
        assert cli.main(["punch", str(other), "--ridge", str(tiny_punch_ridge_file), "-o", str(out),
                         "-q", "--force"]) == 0
        assert listing(tmp_path) == ["o.csv", "other.toml"]


# ------------------------------------------------------------ 7. outputs commit together
def test_failing_plot_leaves_no_csv_and_keeps_the_old_output(tiny_punch_ridge_file,
                                                             tiny_punch_scene_file, tmp_path,
                                                            capsys, monkeypatch):
    import ridge_plots.punch as punch

    def broken_plot(*args, **kwargs):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(punch, "plot_punch", broken_plot)
    out, png = tmp_path / "o.csv", tmp_path / "o.png"
    out.write_text("old results\n")
    assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge", str(tiny_punch_ridge_file),
                     "-o", str(out), "--plot", str(png), "-q"]) == 1
    one_line_error(capsys.readouterr().err, "ridge punch: error: ", "No space left on device")
    assert listing(tmp_path) == ["o.csv"] and out.read_text() == "old results\n"


def test_every_command_states_the_overwrite_policy(capsys):
    from ridge_cli.outputs import OVERWRITE_NOTE
    for command in cli.COMMANDS:
        with pytest.raises(SystemExit):
            cli.main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert " ".join(OVERWRITE_NOTE.split()) in text, command


def test_ship_refuses_the_ridge_of_another_scene_before_the_run(tmp_path, capsys):
    scene = tmp_path / "ship.toml"
    text = SHIP_SMALL_SCENE.read_text()
    assert "keel_height = 0.20" in text
    scene.write_text(text.replace("keel_height = 0.20", "keel_height = 0.25"))
    assert cli.main(["ship", str(scene), "--ridge",
                     str(SHIP_SMALL_RIDGE), "-o",
                     str(tmp_path / "o.csv"), "-q"]) == 2
    one_line_error(capsys.readouterr().err, "ridge ship: error: ", "ship_small.npz",
                   "ridge.keel_height = 0.2 there, 0.25 here", "--force")
    assert listing(tmp_path) == ["ship.toml"]


@pytest.mark.parametrize("mode", ["monolithic", "cosim"])
def test_ship_run_that_cannot_finish_is_refused_before_it_starts(tmp_path, capsys, mode):
    """--frac 1e-300: a DEM step of ~1e-304 s, 1e305 steps for ship_small's max_time."""
    start = time.perf_counter()
    assert cli.main(["ship", str(SHIP_SMALL_SCENE), "--mode", mode,
                     "--frac", "1e-300", "-o", str(tmp_path / "o.csv"), "-q"]) == 2
    assert time.perf_counter() - start < 60.0
    one_line_error(capsys.readouterr().err, "ridge ship: error: the ship run (ship.max_time / "
                   "the DEM step): ", "time steps", "limit 100,000,000 steps", "--allow-large")
    assert listing(tmp_path) == []


def test_punch_axis_away_from_the_ridge_built_here_is_refused(tmp_path, capsys):
    other = tmp_path / "far.toml"
    other.write_text(SCENE.replace("facet_count = 12", "facet_count = 12\nposition_x = 40.0"))
    assert cli.main(["punch", str(other), "-o", str(tmp_path / "o.csv"), "-q",
                     "--allow-short"]) == 2
    one_line_error(capsys.readouterr().err, "ridge punch: error: the ridge built here: ",
                   "nowhere near the punch", "x = 40 m", "--force")
    assert listing(tmp_path) == ["far.toml"]


def test_ship_interrupt_saves_the_checkpoint(tmp_path, capsys, monkeypatch):
    """`ridge ship --mode monolithic --checkpoint`: Ctrl-C (at the next output row) saves the
    state, one line, exit 130, no CSV (continuing a ship checkpoint bit for bit is
    tests/test_ship_cosim.py's)."""
    import dem_core.engine.limits as limits
    monkeypatch.setattr(limits, "interrupt_requested", lambda: True)
    ckpt, out = tmp_path / "state.npz", tmp_path / "o.csv"
    assert cli.main(["ship", str(SHIP_SMALL_SCENE), "--max-time", "0.05",
                     "-o", str(out), "-q", "--checkpoint", str(ckpt)]) == 130
    one_line_error(capsys.readouterr().err, "ridge ship: interrupted at t = ", str(ckpt))
    assert listing(tmp_path) == ["state.npz"]


def test_a_second_ctrl_c_names_the_checkpoint_of_the_last_save(tiny_punch_scene_file, tmp_path,
                                                               capsys, monkeypatch):
    """A second Ctrl-C interrupts at once, without a save: the line names the checkpoint
    that an earlier save left (so the user knows the run can still continue), not "nothing
    written"; without such a file it says nothing was written."""
    import ridge_cli.cmd_build as cmd_build

    def interrupted_at_once(args):
        raise KeyboardInterrupt
    monkeypatch.setattr(cmd_build, "run", interrupted_at_once)
    ckpt = tmp_path / "state.npz"
    argv = ["build", str(tiny_punch_scene_file), "-o", str(tmp_path / "r.npz"), "--checkpoint",
            str(ckpt)]
    assert cli.main(argv) == 130
    one_line_error(capsys.readouterr().err, "ridge build: interrupted; nothing written")
    ckpt.write_bytes(b"saved earlier")
    assert cli.main(argv) == 130
    one_line_error(capsys.readouterr().err, f"the checkpoint {ckpt} holds the last saved state",
                   "run the same command to continue from there")


def _ship_in_its_loop(tmp_path, mode):
    """`ridge ship scenes/ship_small.toml --mode MODE` in a subprocess, 3 s after its ridge FMU
    is built (into the master's loop: FMUs loaded, the ridge world built, the bow in the
    rubble); returns (process, the CSV path it was told to write)."""
    fmus, out = tmp_path / "fmus", tmp_path / "o.csv"
    proc = subprocess.Popen([sys.executable, "-m", "ridge_cli", "ship",
                             str(SHIP_SMALL_SCENE), "--mode", mode,
                             # 5 s: on an idle machine 1 s of it ended before the signal came
                             "--max-time", "5.0", "--fmu-dir", str(fmus), "-o", str(out), "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO_ROOT)
    deadline = time.time() + 120
    while not (fmus / "Ridge.fmu").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(3.0)
    return proc, out


@pytest.mark.parametrize("mode", ["cosim", "osp"])
def test_real_ctrl_c_stops_a_cosimulation_between_steps(tmp_path, mode):
    """SIGINT to `ridge ship --mode cosim|osp`: taken between communication steps (not inside
    an FMU's call, which made the ridge FMU fatal: "doStep ... failed with status 4"), exit 130,
    one line, nothing on stdout (libcosim's debug log), no CSV."""
    proc, out = _ship_in_its_loop(tmp_path, mode)
    proc.send_signal(signal.SIGINT)
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    one_line_error(err, "ridge ship: interrupted at t = ", "nothing written")
    assert stdout == ""   # libcosim logs each FMU load and FMI call to stdout at debug level
    assert not out.exists()


def test_two_ctrl_c_into_a_cosimulation_exit_130_with_one_line(tmp_path):
    """Two SIGINT 0.01 s apart into `ridge ship --mode cosim`: the second lands inside the ridge
    FMU's doStep (the DEM takes most of a step), which made that FMU fatal and the run end in
    "doStep ... failed with status 4", rc 1 (benchmarks/fuzz_scenes.py, signals, seed 34):
    now an interrupt, 130, one line, no CSV."""
    proc, out = _ship_in_its_loop(tmp_path, "cosim")
    proc.send_signal(signal.SIGINT)
    time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    one_line_error(err, "ridge ship: interrupted")
    assert not out.exists()


def test_sigterm_stops_a_cosimulation_and_removes_its_temporary_folders(tmp_path):
    """SIGTERM to `ridge ship --mode cosim` (what `timeout` and `docker stop` send): taken as
    Ctrl-C between communication steps: exit 143, one line, no CSV, and the run's temporary
    folders (its FMUs, their unpacked copies: ~6 MB) gone from TMPDIR (before: rc -15, no
    message, the folders left)."""
    tmp, out = tmp_path / "tmp", tmp_path / "o.csv"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    proc = subprocess.Popen([sys.executable, "-m", "ridge_cli", "ship",
                             str(SHIP_SMALL_SCENE), "--mode", "cosim",
                             "--max-time", "5.0", "-o", str(out), "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO_ROOT, env=env)
    deadline = time.time() + 60
    # in the master's loop: the FMUs built into TMPDIR and unpacked there by fmpy
    while (len(list(tmp.glob("tmp*/modelDescription.xml"))) < 4 and time.time() < deadline
           and proc.poll() is None):
        time.sleep(0.05)
    time.sleep(0.5)
    assert proc.poll() is None and list(tmp.glob("ridge_ship_*")), list(tmp.iterdir())
    proc.send_signal(signal.SIGTERM)
    stdout, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    one_line_error(err, "ridge ship: terminated (SIGTERM) at t = ", "nothing written")
    assert not out.exists()
    assert list(tmp.iterdir()) == []


def _raise_simulation_error():
    from dem_core.engine.errors import SimulationError
    raise SimulationError(7, 0.25, "deep overlap", "overlap 0.6 of the volume")


def test_simulation_error_crosses_a_process_boundary_whole():
    """Study and sweep workers are processes: their SimulationError reaches the parent by
    pickle, and must arrive as itself (the CLI turns it into one line), not as a TypeError."""
    import pickle
    from concurrent.futures import ProcessPoolExecutor

    from dem_core.engine.errors import SimulationError
    error = pickle.loads(pickle.dumps(SimulationError(3, 1.5, "non-finite state", "vx = nan")))
    assert (error.particle, error.time, error.cause, error.detail) == (3, 1.5, "non-finite state",
                                                                       "vx = nan")
    assert str(error) == "particle 3 at t = 1.5 s: non-finite state (vx = nan)"
    with ProcessPoolExecutor(max_workers=1) as pool:
        with pytest.raises(SimulationError, match="particle 7 at t = 0.25 s: deep overlap"):
            pool.submit(_raise_simulation_error).result()


# a `ridge` process whose parser load is where the signal lands (found by
# benchmarks/fuzz_scenes.py: a signal in the first second or two of a busy machine, while the
# parser and numba load, came before the command's own handling)
_EARLY_SIGNAL = """
import os, signal, sys
import ridge_cli.main as m
real = m.build_parser
SIG = getattr(signal, sys.argv[1])
def loading():
    os.kill(os.getpid(), SIG)
    return real()
m.build_parser = loading
sys.argv = ["ridge", "build", sys.argv[2], "-o", sys.argv[3], "-q"]
sys.exit(m.main())
"""

_SIGNAL_AFTER = """
import os, signal, sys
import ridge_cli.main as m
sys.argv = ["ridge", "build", sys.argv[1], "-o", sys.argv[2], "-q"]
status = m.main()
os.kill(os.getpid(), signal.SIGTERM)      # a second stop signal once the command is done
os.kill(os.getpid(), signal.SIGINT)
sys.exit(status)
"""


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_stop_signal_while_the_parser_loads_is_one_line_and_128_plus_signal(tmp_path, sig):
    """Before: SIGTERM killed the process (rc -15, no message), SIGINT gave a KeyboardInterrupt
    traceback."""
    out = tmp_path / "r.npz"
    proc = subprocess.run([sys.executable, "-c", _EARLY_SIGNAL, sig, str(tmp_path / "s.toml"),
                           str(out)], capture_output=True, text=True, cwd=REPO_ROOT, timeout=120)
    said = "interrupted" if sig == "SIGINT" else "terminated (SIGTERM)"
    assert proc.returncode == 128 + getattr(signal, sig), (proc.returncode, proc.stderr)
    one_line_error(proc.stderr, f"ridge build: {said} before the command started; nothing "
                   "written")
    assert os.listdir(tmp_path) == []


def test_a_stop_signal_after_the_command_keeps_its_status(tmp_path):
    """Before: the command's handlers were gone once it returned: a second SIGTERM (a
    scheduler repeating itself) killed the process after its line (rc -15)."""
    proc = subprocess.run([sys.executable, "-c", _SIGNAL_AFTER, str(tmp_path / "s.toml"),
                           str(tmp_path / "r.npz")], capture_output=True, text=True,
                          cwd=REPO_ROOT, timeout=120)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    one_line_error(proc.stderr, "ridge build: error: scene file", "no such file")


def test_a_child_processes_temporary_files_go_with_the_command(tmp_path, capsys, monkeypatch):
    """Before: a child (the C compiler building an FMU's shim) killed by a second Ctrl-C left
    its cc*.o / cc*.s in TMPDIR (found by benchmarks/fuzz_scenes.py on ridge ship --mode
    cosim). Now the children's TMPDIR is the command's own, removed at its end."""
    import ridge_cli.cmd_rubble as rubble
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    seen = []

    def compiler_then_ctrl_c(args):
        out = subprocess.run(["sh", "-c", 'touch "${TMPDIR:-/tmp}/ccX1.o"; echo "$TMPDIR"'],
                             capture_output=True, text=True, check=True).stdout.strip()
        seen.append(out)
        raise KeyboardInterrupt
    monkeypatch.setattr(rubble, "run", compiler_then_ctrl_c)
    assert cli.main(["rubble", "--n", "5", "-o", str(tmp_path / "r.png")]) == 130
    one_line_error(capsys.readouterr().err, "ridge rubble: interrupted")
    assert os.listdir(tmp) == [] and seen and not Path(seen[0]).exists()
    assert os.environ["TMPDIR"] == str(tmp)


def test_an_interrupt_while_an_fmu_is_unpacked_leaves_no_folder(tmp_path, monkeypatch):
    """Before: Ctrl-C inside fmpy's extract() (after it had made its folder, before it returned
    it) left the unpacked FMU in TMPDIR (found by benchmarks/fuzz_scenes.py: two Ctrl-C 0.01 s
    apart into ridge ship --mode cosim)."""
    import tempfile

    import fmpy

    from ridge_cosim.master import Network
    from models.fmu_build import build_fmu
    fmu = build_fmu("models.open_water:OpenWaterResistance", tmp_path / "fmu")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    real = fmpy.extract

    def interrupted(filename, unzipdir=None, include=None):
        real(filename, unzipdir=unzipdir, include=include)
        raise KeyboardInterrupt       # after the files are out, before the caller has the folder
    monkeypatch.setattr(fmpy, "extract", interrupted)
    net = Network()
    net.add("ow", fmu)
    with pytest.raises(KeyboardInterrupt):
        net.run(0.1, 0.05)
    assert os.listdir(tmp) == []


def test_a_killed_commands_children_folder_goes_at_the_next_command(tmp_path, capsys,
                                                                  monkeypatch):
    """A SIGKILLed ridge process cannot remove the TMPDIR its children got; the next command
    removes the folders of processes that are gone (and keeps those of live ones)."""
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    gone = tmp_path / f"ridge-children-{dead.pid}-abc"
    alive = tmp_path / f"ridge-children-{os.getppid()}-def"
    for folder in (gone, alive):
        folder.mkdir()
        (folder / "cc1.o").write_text("x")
    assert cli.main(["build", str(tmp_path / "none.toml"), "-o", str(tmp_path / "r.npz")]) == 2
    capsys.readouterr()
    assert not gone.exists() and alive.exists()
