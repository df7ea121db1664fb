"""The ridge FMU (fmu_ridge.build, ridge fmu): validation, full FMU state, errors a master can
handle, several instances in one process, and the FMU as a thin shell over the component."""
from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from fmu_ridge.ridge_element import RidgeForceElement
from ridge_cli.main import main

from tests.support.fmu_hosts import H, OUTPUTS, VX, X0, Y0, Z0, Ridge
from tests.support.shipped import REPO_ROOT, PUNCH_SMALL_SCENE, SHIP_SMALL_SCENE, SHIP_SMALL_RIDGE

SCENE = SHIP_SMALL_SCENE
RIDGE = SHIP_SMALL_RIDGE


@pytest.fixture(scope="module")
def ridge_fmu(ship_small_fmus):
    """ship_small's ridge FMU, the one build_ridge_fmu(SCENE, RIDGE) writes: the session's
    (tests/conftest.py), read only."""
    return ship_small_fmus["ridge"]


def hull_x(k):
    return X0 + VX * H * k


def test_ridge_fmu_validates_and_is_self_contained(ridge_fmu):
    assert validate_fmu(str(ridge_fmu)) == []
    md = read_model_description(str(ridge_fmu))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    with zipfile.ZipFile(ridge_fmu) as archive:
        names = set(archive.namelist())
    for resource in ("scene.toml", "ridge.npz", "hull/hull_parts.txt", "hull/bow.obj"):
        assert f"resources/{resource}" in names
    starts = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    assert (starts["scene_file"], starts["ridge_file"], starts["hull_dir"]) == (
        "scene.toml", "ridge.npz", "hull")
    # the outputs depend on the DEM history, not algebraically on the inputs
    assert all(not u.dependencies for u in md.outputs)


def test_start_values_and_default_experiment_are_the_scene_s(ridge_fmu):
    """The hull inputs start where the scene puts the ship and the DefaultExperiment is the
    scene's ride (before issue 32: the hull at the origin, inside the rubble, so a host that set
    no inputs had its first step refused; and 0-30 s for a 6 s scene): run on its own with the
    start values, the FMU steps."""
    md = read_model_description(str(ridge_fmu))
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "input"}
    assert (starts["hull.x"], starts["hull.y"], starts["hull.z"], starts["hull.vx"]) == (
        X0, Y0, Z0, VX)
    assert all(value == 0.0 for name, value in starts.items()
               if name not in ("hull.x", "hull.y", "hull.z", "hull.vx"))
    # the engine settings start at the scene's (issue 30 part 4: no "-1 = the scene's")
    from dem_core.config.scene import load_scene
    scene = load_scene(SCENE)
    params = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"
              and v.name in ("frac", "sleep_speed", "contact_reuse")}
    assert params == {"frac": scene.ridge.frac, "sleep_speed": scene.ridge.sleep_speed,
                      "contact_reuse": scene.ridge.contact_reuse}
    experiment = md.defaultExperiment
    assert (float(experiment.startTime), float(experiment.stopTime),
            float(experiment.stepSize)) == (0.0, 6.0, 0.01)  # ship_small: ship.max_time = 6 s
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(ridge_fmu)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="alone")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        for k in range(3):
            fmu.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        assert fmu.getReal([vr["dem_steps"]])[0] > 0
        fmu.terminate()
    finally:
        fmu.freeInstance()


def test_the_dem_step_without_an_engine_is_the_element_s():
    """ridge_cosim.ship_run checks the ridge FMU's DEM steps with fmu_ridge.ridge_element.
    dem_time_step (the world, no engine): the element's step, for the scene's settings and
    overridden ones (the scene with them, dem_core.config.scene.with_engine_settings)."""
    from dem_core.io.ridgefile import load_ridge
    from dem_core.config.scene import load_scene, with_engine_settings
    from fmu_ridge.ridge_element import dem_time_step, ridge_world
    from models.scene_hull import scene_hull
    base, ridge = load_scene(SCENE), load_ridge(RIDGE)
    hull = scene_hull(base.ship)
    for settings in ({}, {"frac": 0.37, "sleep_speed": 0.003}):
        scene = with_engine_settings(base, **settings)
        world = ridge_world(scene, ridge, hull)[0]
        element = RidgeForceElement.from_scene(scene, ridge, hull, **settings)
        element.prepare()
        assert dem_time_step(scene, world) == element.dem_dt_max
        assert dem_time_step(scene, world, 1e-5) == min(element.dem_dt_max, 1e-5)
    with pytest.raises(ValueError, match="ridge.frac"):    # the scene's own field spec
        RidgeForceElement.from_scene(base, ridge, hull, frac=0.0).prepare()


def test_ridge_fmu_outputs_equal_the_component_bit_for_bit(ridge_fmu):
    from dem_core.io.ridgefile import load_ridge
    from dem_core.config.scene import load_scene
    plain = RidgeForceElement.from_scene(load_scene(SCENE), load_ridge(RIDGE))
    plain.set_inputs(hull__x=X0, hull__y=Y0, hull__z=Z0, hull__vx=VX)
    plain.initialize(0.0)
    fmu = Ridge(ridge_fmu)
    try:
        for k in range(1, 46):      # the bow meets the rubble at about k = 38
            plain["hull.x"] = hull_x(k)
            assert plain.step((k - 1) * H, H)
            fmu.step(hull_x(k))
            assert fmu.outputs() == [plain[n] for n in OUTPUTS]
        # the hull has reached the rubble: the check compared real contact forces
        assert plain["force.fx"] < 0.0 and plain["touching_pairs"] > 0
        assert plain["dem_steps"] == 45 * math.ceil(H / plain.dem_dt_max)
    finally:
        fmu.close()


def test_restore_and_redo_is_bit_identical_through_serialised_state(ridge_fmu):
    fmu = Ridge(ridge_fmu)
    try:
        for k in range(1, 11):
            fmu.step(hull_x(k))
        state = fmu.fmu.getFMUstate()
        blob = fmu.fmu.serializeFMUstate(state)
        fmu.fmu.freeFMUstate(state)
        t_saved = fmu.t
        first = []
        for k in range(11, 21):
            fmu.step(hull_x(k))
            first.append(fmu.outputs())
        restored = fmu.fmu.deSerializeFMUstate(blob)
        fmu.fmu.setFMUstate(restored)
        fmu.fmu.freeFMUstate(restored)
        fmu.t = t_saved
        again = []
        for k in range(11, 21):
            fmu.step(hull_x(k))
            again.append(fmu.outputs())
        assert again == first
        assert blob[:2] == b"PK"  # numpy .npz (zip), read back with allow_pickle=False
    finally:
        fmu.close()


def test_nan_input_and_bad_step_are_discarded_and_a_retry_works(ridge_fmu, capsys):
    fmu = Ridge(ridge_fmu)
    try:
        for k in range(1, 4):
            fmu.step(hull_x(k))
        before = fmu.outputs()
        for bad_x, bad_h in ((math.nan, H), (math.inf, H), (hull_x(4), 0.0), (hull_x(4), -H)):
            fmu.set_state(bad_x)
            with pytest.raises(FMICallException) as exc:
                fmu.fmu.doStep(currentCommunicationPoint=fmu.t, communicationStepSize=bad_h)
            assert exc.value.status in (2, 3)  # fmi2Discard / fmi2Error, never fatal
            assert fmu.outputs() == before
        err = capsys.readouterr()
        text = err.out + err.err
        assert "hull.x = nan" in text and "step size" in text
        fmu.step(hull_x(4))  # the instance is usable: a valid retry is accepted
        assert all(math.isfinite(v) for v in fmu.outputs())
    finally:
        fmu.close()


def test_a_step_beyond_the_dem_step_limit_is_refused_at_once(ridge_fmu, capsys):
    """doStep(h = 1e6 s) would take 5.7e9 DEM steps (before issue 32 it, and h = 100 s with
    5.7e5 steps, did not return): the limit is the CLI's (1e8 DEM steps, the parameter
    max_dem_steps), the refusal is fmi2Discard at once with h and the step count logged, the
    instance keeps its state, fmi2Terminated stays false and the next valid step goes on."""
    import time

    from fmpy.fmi2 import fmi2Terminated

    from dem_core.engine.limits import MAX_STEPS
    from fmu_ridge.ridge_element import MAX_STEPS as ELEMENT_DEFAULT

    assert ELEMENT_DEFAULT == MAX_STEPS
    for parameters, h in (({}, 1e6), ({"max_dem_steps": 1000}, 100.0)):
        fmu = Ridge(ridge_fmu, parameters=parameters)
        try:
            fmu.step(hull_x(1))
            before = fmu.outputs()
            capsys.readouterr()
            start = time.perf_counter()
            with pytest.raises(FMICallException) as exc:
                fmu.fmu.doStep(currentCommunicationPoint=fmu.t, communicationStepSize=h)
            assert time.perf_counter() - start < 2.0
            assert exc.value.status == 2
            err = capsys.readouterr()
            text = err.out + err.err
            assert f"h = {h!r} s" in text and "DEM steps" in text and "max_dem_steps" in text
            assert fmu.outputs() == before
            assert fmu.fmu.getBooleanStatus(fmi2Terminated) is False
            fmu.step(hull_x(2))  # ~23 DEM steps: within either limit
            assert fmu.outputs()[OUTPUTS.index("dem_steps")] > before[OUTPUTS.index("dem_steps")]
        finally:
            fmu.close()


def test_a_hull_state_beyond_the_dem_s_domain_is_refused_naming_the_input(ridge_fmu, capsys):
    """vx = 1e6 m/s (before issue 32: accepted, fx -1549 N), the CG 1 km away (outside the
    engine's scene domain), or a yaw rate whose bow moves faster than 100 m/s: fmi2Discard
    with the input named, the instance kept (fmi2Terminated false) and the next valid step
    goes on.  The modelDescription carries the ranges."""
    from fmpy.fmi2 import fmi2Terminated

    md = read_model_description(str(ridge_fmu))
    ranges = {v.name: (v.min, v.max) for v in md.modelVariables}
    assert tuple(map(float, ranges["hull.vx"])) == (-100.0, 100.0)
    assert tuple(map(float, ranges["max_overlap_fraction"])) == (0.0, 1.0)
    assert ranges["touching_pairs"][0] is not None and float(ranges["touching_pairs"][0]) == 0.0
    fmu = Ridge(ridge_fmu)
    try:
        fmu.step(hull_x(1))
        before = fmu.outputs()
        k = 2
        for inputs, expected in (({"hull.vx": 1.0e6}, "hull.vx = 1000000.0 m/s outside its range"),
                                 ({"hull.x": 1000.0}, "hull.x = 1000 m is outside the scene domain"),
                                 ({"hull.wz": 50.0}, "the hull's fastest point would move at")):
            fmu.set_state(hull_x(k))
            fmu.fmu.setReal([fmu.vr[n] for n in inputs], list(inputs.values()))
            capsys.readouterr()
            with pytest.raises(FMICallException) as exc:
                fmu.fmu.doStep(currentCommunicationPoint=fmu.t, communicationStepSize=H)
            assert exc.value.status == 2
            err = capsys.readouterr()
            assert expected in err.out + err.err
            assert fmu.outputs() == before
            assert fmu.fmu.getBooleanStatus(fmi2Terminated) is False
            fmu.fmu.setReal([fmu.vr[n] for n in inputs], [0.0 if n != "hull.x" else hull_x(k)
                                                          for n in inputs])
        fmu.step(hull_x(k))
        assert all(math.isfinite(v) for v in fmu.outputs())
    finally:
        fmu.close()


def test_missing_ridge_file_fails_initialisation_with_its_name(ridge_fmu, tmp_path, capsys):
    missing = str(tmp_path / "no_such_ridge.npz")
    md = read_model_description(str(ridge_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(ridge_fmu)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bad")
    fmu.instantiate(loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.setString([vr["ridge_file"]], [missing])
    fmu.enterInitializationMode()
    try:
        fmu.exitInitializationMode()
    except FMICallException as exc:
        assert exc.status in (2, 3)
    with pytest.raises(FMICallException):
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=H)
    assert math.isnan(fmu.getReal([vr["force.fx"]])[0])
    fmu.terminate()
    fmu.freeInstance()
    err = capsys.readouterr()
    assert "no_such_ridge.npz" in err.out + err.err


def test_two_instances_in_one_process_do_not_interfere(ridge_fmu):
    """A and B step interleaved, B's hull 0.12 m further on (in the rubble): each equals its
    own solo run."""
    def solo(offset):
        fmu = Ridge(ridge_fmu, name=f"solo{offset}", x0=X0 + offset)
        try:
            rows = []
            for k in range(1, 13):
                fmu.step(hull_x(k) + offset)
                rows.append(fmu.outputs())
            return rows
        finally:
            fmu.close()
    alone_a, alone_b = solo(0.0), solo(0.12)
    a, b = Ridge(ridge_fmu, "a"), Ridge(ridge_fmu, "b", x0=X0 + 0.12)
    try:
        rows_a, rows_b = [], []
        for k in range(1, 13):
            a.step(hull_x(k))
            b.step(hull_x(k) + 0.12)
            rows_a.append(a.outputs())
            rows_b.append(b.outputs())
    finally:
        a.close()
        b.close()
    assert rows_a == alone_a and rows_b == alone_b
    assert rows_b[-1][0] < 0.0 and rows_a != rows_b  # B pushes rubble, A not yet


def test_ridge_fmu_command(tmp_path, capsys):
    target = tmp_path / "out" / "MyRidge.fmu"
    assert main(["fmu", str(SCENE), "--ridge", str(RIDGE), "-o", str(target),
                 "--model-identifier", "MyRidge"]) == 0
    assert read_model_description(str(target)).coSimulation.modelIdentifier == "MyRidge"
    assert str(target) in capsys.readouterr().out
    # a punch scene is refused before anything is written
    bad = tmp_path / "bad.fmu"
    assert main(["fmu", str(PUNCH_SMALL_SCENE), "--ridge", str(RIDGE),
                 "-o", str(bad)]) == 2
    assert not bad.exists()
    assert "ship" in capsys.readouterr().err


def test_ridge_fmu_help_points_at_the_design_doc_section(capsys):
    """`ridge fmu --help` names docs/design.md's section 'FMUs in other hosts' (it said "see
    README, FMUs in other hosts" after that section had moved out of the README)."""
    with pytest.raises(SystemExit):
        main(["fmu", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "README" not in text
    assert "docs/design.md, section 'FMUs in other hosts'" in text
    assert "## FMUs in other hosts" in (REPO_ROOT / "docs" / "design.md").read_text()


def test_hull_wrench_balances_the_rubble_momentum():
    """Newton's third law and momentum: with only contact forces on (no gravity, buoyancy, drag,
    cohesion; no level-ice plane), the rubble's momentum changes by the impulse of the hull's
    reaction (minus the element's wrench) and of the end walls. Velocity Verlet applies each
    step's start and end force half each, so over steps k = 1..n: dp = sum dt (F_k-1 + F_k)/2."""
    import tomllib

    from dem_core.io.ridgefile import load_ridge
    from dem_core.config.scene import parse_scene
    data = tomllib.loads(SCENE.read_text())
    data["scene"]["effects"] = ["ridge_contact", "friction", "damping"]
    scene = parse_scene(data, base_dir=SCENE.parent, source=SCENE)
    element = RidgeForceElement.from_scene(scene, load_ridge(RIDGE))
    x = X0 + 0.10  # the bow already in the rubble (it meets it at X0 + 0.057 m)
    element.set_inputs(hull__x=x, hull__y=Y0, hull__z=Z0, hull__vx=VX)
    element.initialize(0.0)
    sim = element.sim
    dyn = sim.world.dynamic_bodies
    mass = 1.0 / sim.world.inverse_mass[dyn]

    def momentum():
        return (mass[:, None] * sim.world.velocity[dyn]).sum(axis=0)

    def force_on_rubble():
        hull = -np.array([element[f"force_end.f{c}"] for c in "xyz"])
        return hull - sim.plane_reactions().sum(axis=0)

    dt = element.dem_dt_max
    p0, previous = momentum(), force_on_rubble()
    impulse = np.zeros(3)
    for k in range(200):
        x += VX * dt
        element["hull.x"] = x
        assert element.step(k * dt, dt) and element["dem_dt"] == dt
        current = force_on_rubble()
        impulse += 0.5 * dt * (previous + current)
        previous = current
    change = momentum() - p0
    assert np.linalg.norm(impulse) > 1e-4  # real contact: about 0.01 N s here
    np.testing.assert_allclose(change, impulse, rtol=0, atol=1e-9 * np.abs(impulse).max())


def test_ridge_fmu_runs_in_a_c_host_like_in_fmpy(ridge_fmu):
    """The ridge FMU in the plain C host (dlopen, clean environment: no PYTHONPATH, no preload)
    gives fmpy's outputs bit for bit and the host exits 0 (numba, scipy and the DEM state
    are torn down cleanly at interpreter finalisation)."""
    from tests.support.fmu_hosts import run_c_host, run_fmpy
    steps = 8
    inputs = {"hull.x": [X0 + 0.12 + VX * H * k for k in range(steps + 1)], "hull.y": Y0,
              "hull.z": Z0, "hull.vx": VX}
    outputs = ["force.fx", "force.fz", "force.my", "touching_pairs", "dem_steps"]
    host = run_c_host(ridge_fmu, {}, inputs, steps, H, outputs=outputs, timeout=600)
    reference = run_fmpy(ridge_fmu, {}, inputs, steps, H, outputs=outputs)
    assert host == reference
    assert host["force.fx"][-1] < 0.0  # in contact: real DEM forces compared


def test_an_unstable_dem_step_is_discarded_with_the_engine_cause(ridge_fmu, capsys):
    """The hull thrown 0.6 m into the rubble within one 4 ms step: the engine's guard stops the
    DEM (deep overlap); the FMU answers Discard naming that cause, keeps its state, and the
    master's retry along the real path goes on."""
    fmu = Ridge(ridge_fmu, x0=X0 + 0.12)
    try:
        fmu.step(hull_x(1) + 0.12)
        before = fmu.outputs()
        fmu.set_state(hull_x(2) + 0.72)
        with pytest.raises(FMICallException) as exc:
            fmu.fmu.doStep(currentCommunicationPoint=fmu.t, communicationStepSize=H)
        assert exc.value.status == 2
        assert fmu.outputs() == before
        err = capsys.readouterr()
        assert "DEM step failed" in err.out + err.err and "overlap" in err.out + err.err
        fmu.step(hull_x(2) + 0.12)
        assert all(math.isfinite(v) for v in fmu.outputs())
    finally:
        fmu.close()
