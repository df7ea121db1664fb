"""Ship–ridge co-simulation against its monolithic reference (ridge_cosim.ship_run, issue 13).

The small ship scene (Table 9 ship, the shipped 163-piece ridge) for its first 0.4 s (the bow
in contact from about 0.2 s): the monolithic run (ship advanced at every DEM step) is the reference; the fmpy
master's Gauss–Seidel co-simulation must converge to it as the communication step shrinks,
libcosim and the fmpy master must agree at the same Jacobi step, and the error-controlled
master must meet its tolerance with fewer steps than the fixed step that meets it.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ridge_cosim.ship_run import run_ship
from dem_core.config.scene import load_scene
from tests.support.shipped import SHIP_SMALL_SCENE, SHIP_SMALL_RIDGE

SCENE = SHIP_SMALL_SCENE
RIDGE = SHIP_SMALL_RIDGE
T_END = 0.4  # s: the bow meets the rubble of the shipped ridge at about 0.2 s
ARRIVAL = 0.37  # m/s, Table 9


@pytest.fixture(scope="module")
def scene():
    return load_scene(SCENE)


@pytest.fixture(scope="module")
def monolithic(scene):
    return run_ship(scene, RIDGE, mode="monolithic", max_time=T_END, output_every=1)


def rms_vs(reference, result) -> float:
    """RMS of the surge-velocity difference at the co-simulation's communication points."""
    ref = np.interp(result["time"], reference["time"], reference["vx"])
    return float(np.sqrt(np.mean((result["vx"] - ref) ** 2)))


def test_monolithic_reference_is_the_ship_pushing_into_the_ridge(monolithic):
    c, info = monolithic.columns, monolithic.info
    assert info["steps"] == math.floor(T_END / info["dt"] + 1e-9)
    assert info["pieces"] == 163
    # the ridge resists (negative surge force), the hull touches rubble, the state is finite
    assert c["ridge_fx"][-1] < 0.0 and c["touching_pairs"][-1] > 0
    assert all(np.all(np.isfinite(c[k])) for k in c)
    # and the ship, self-propelled at its level-ice equilibrium, slows only by the ridge force:
    # d(vx)/dt = F_ridge / (m + a11) within the level-ice slope's small restoring term
    m = 1433.13 * 1.05
    impulse = np.trapezoid(c["ridge_fx"], c["time"])
    dv = c["vx"][-1] - c["vx"][0]
    assert dv < 0 and dv == pytest.approx(impulse / m, rel=0.05)


@pytest.fixture(scope="module")
def gauss_seidel(scene, ship_small_fmus, monolithic):
    """{H: (RMS vx error vs monolithic, communication steps)} of fixed-step Gauss-Seidel runs."""
    out = {}
    for h in (0.02, 0.01, 0.005):
        run = run_ship(scene, RIDGE, mode="cosim", step=h, max_time=T_END, fmus=ship_small_fmus)
        out[h] = (rms_vs(monolithic, run), run.info["accepted_steps"])
    return out


def test_gauss_seidel_converges_to_the_monolithic_run(gauss_seidel):
    steps = sorted(gauss_seidel, reverse=True)
    errors = [gauss_seidel[h][0] for h in steps]
    orders = [math.log2(a / b) for a, b in zip(errors, errors[1:])]
    print(f"Gauss-Seidel RMS vx error vs monolithic at H = {steps}: {errors} m/s; "
          f"observed orders {orders}")
    assert errors[-1] < 0.01 * ARRIVAL
    assert errors[0] > errors[1] > errors[2]
    assert min(orders) >= 0.8


def test_error_controlled_step_meets_its_tolerance_with_fewer_steps(scene, ship_small_fmus,
                                                                    monolithic,
                                                                    gauss_seidel):
    tolerance = 3e-4  # drift rate of vx per second, relative to the arrival speed
    run = run_ship(scene, RIDGE, mode="cosim", step=0.01, tolerance=tolerance, max_time=T_END,
                   fmus=ship_small_fmus)
    error = rms_vs(monolithic, run)
    # meets its tolerance: the global error stays below tolerance x scale x duration
    assert error <= tolerance * ARRIVAL * T_END
    # the step varied: small where the contact sets in, larger before and after
    steps = np.diff(run["time"])
    assert steps.max() > 4 * steps.min()
    # a fixed step as accurate as this run needs more steps than it took, rejected ones
    # included: the fixed runs' errors lie on one power law, error = C steps^-p (p about 1,
    # tested above; least squares in log-log), so the fixed run as accurate takes
    # (C / error)^(1/p) steps. A first-order C from each run alone spread by 20 % on the
    # shipped bonded ridge (orders 1.17, 1.10).
    attempts = run.info["accepted_steps"] + run.info["rejected_steps"]
    log_n = np.log([n for _, n in gauss_seidel.values()])
    log_e = np.log([e for e, _ in gauss_seidel.values()])
    slope, intercept = np.polyfit(log_n, log_e, 1)
    assert np.max(np.abs(log_e - (intercept + slope * log_n))) < math.log(1.05)
    fixed_steps_needed = math.exp((intercept - math.log(error)) / -slope)
    print(f"error-controlled: RMS {error:.3g} m/s in {run.info['accepted_steps']} steps "
          f"(+{run.info['rejected_steps']} rejected); a fixed step as accurate: "
          f"{fixed_steps_needed:.0f} steps; fixed steps: {gauss_seidel}")
    assert attempts < fixed_steps_needed


def test_libcosim_and_fmpy_agree_at_the_same_jacobi_step(scene, ship_small_fmus, monolithic,
                                                         tmp_path):
    # with the loads and maps (libcosim sets the ridge FMU's loads_file and maps_file from the
    # same description as the fmpy master: refused in osp before issue 30 part 2)
    fmpy_run = run_ship(scene, RIDGE, mode="cosim", coupling="jacobi", step=0.02,
                        max_time=T_END, fmus=ship_small_fmus, loads=True, maps=tmp_path / "fmpy")
    osp_run = run_ship(scene, RIDGE, mode="osp", step=0.02, max_time=T_END, fmus=ship_small_fmus,
                       loads=True, maps=tmp_path / "osp")
    parts = [name for name in osp_run.columns if name.startswith("ridge_fx_")
             and not name.endswith(("_bottom", "_side"))]
    assert len(parts) == 5 and osp_run["covered_area_bow"][-1] > 0
    assert np.allclose(sum(osp_run[name] for name in parts), osp_run["ridge_fx"], rtol=1e-9,
                       atol=1e-12)
    for name in parts + ["covered_area_bow"]:
        assert np.allclose(osp_run[name], fmpy_run[name][1:], rtol=1e-9, atol=1e-9), name
    assert osp_run.info["maps"]["patches"] == fmpy_run.info["maps"]["patches"]
    assert (tmp_path / "osp" / "ship_small_hull_maps.vtp").is_file()
    # libcosim reports from the first step on; compare at its points
    ref = {"time": fmpy_run["time"], "vx": fmpy_run["vx"]}
    difference = rms_vs(ref, osp_run)
    assert np.allclose(osp_run["time"], fmpy_run["time"][1:])
    assert difference < 1e-3 * ARRIVAL
    assert np.allclose(osp_run["ridge_fx"], fmpy_run["ridge_fx"][1:], rtol=1e-9, atol=1e-9)
    # and both are co-simulations of the same system as the reference
    assert rms_vs(monolithic, osp_run) < 0.01 * ARRIVAL


def test_ssp_archive_holds_the_same_system_and_validates_against_the_ssp_schema(scene,
                                                                                ship_small_fmus,
                                                                               tmp_path):
    import zipfile

    from fmpy import read_model_description
    from fmpy.ssp.ssd import read_ssd

    from ridge_cosim.osp import write_ssp
    from ridge_cosim.ship_run import ship_network
    # the coupling the FMUs were built for (build_ship_fmus: their start values, the ridge's
    # string-valued motion among them, which the SSP leaves at the start value)
    network = ship_network(scene, ship_small_fmus, coupling="gauss-seidel")
    path = write_ssp(network, tmp_path / "ship.ssp", name=scene.name, stop_time=6.0,
                     step=0.01, coupling="gauss-seidel")
    ssd = read_ssd(str(path))          # validates SystemStructure.ssd against the SSP 1.0 XSD
    components = {c.name: c for c in ssd.system.elements}
    assert set(components) == set(network.instances)
    links = {(c.startElement, c.startConnector, c.endElement, c.endConnector)
             for c in ssd.system.connections}
    assert links == set(network._links)
    with zipfile.ZipFile(path) as archive:
        for name, inst in network.instances.items():
            source = components[name].source
            assert archive.read(source) == Path(inst.path).read_bytes()
            values = {p.name: p.value for b in components[name].parameterBindings
                      for ps in b.parameterValues for p in ps.parameters}
            starts = {v.name: v.start for v in read_model_description(inst.path).modelVariables}
            for key, value in inst.parameters.items():
                if isinstance(value, str):     # no ssv:String: the FMU's start value
                    assert key not in values and starts[key] == value
                    continue
                assert str(value).lower() == values[key].lower() or \
                    float(values[key]) == pytest.approx(float(value), rel=1e-15)
            kinds = {v.name: v.causality for v in read_model_description(inst.path).modelVariables}
            for connector in components[name].connectors:
                assert connector.kind == kinds[connector.name]


def test_monolithic_checkpoint_continues_bit_for_bit(scene, tmp_path):
    whole = run_ship(scene, RIDGE, mode="monolithic", max_time=0.05, output_every=10)
    checkpoint = tmp_path / "ship.npz"
    run_ship(scene, RIDGE, mode="monolithic", max_time=0.02, output_every=10,
             checkpoint=checkpoint)
    assert checkpoint.exists()
    continued = run_ship(scene, RIDGE, mode="monolithic", max_time=0.05, output_every=10,
                         checkpoint=checkpoint)
    assert continued.info["resumed_from_step"] > 0
    for key in whole.columns:
        assert np.array_equal(whole[key], continued[key]), key


def test_the_dem_knobs_reach_the_ridge_fmu_in_every_mode(scene, ship_small_fmus):
    # --frac, --sleep-speed and --contact-reuse set the ridge FMU's parameters in cosim and in
    # osp alike (libcosim once ran its FMUs at the scene's settings whatever was asked)
    t_end = 0.04
    steps = {}
    for mode in ("monolithic", "cosim", "osp"):
        run = run_ship(scene, RIDGE, mode=mode, step=0.02, max_time=t_end, fmus=ship_small_fmus,
                       frac=0.05, contact_reuse=0.05)
        steps[mode] = int(run["dem_steps"][-1])
    default = run_ship(scene, RIDGE, mode="osp", step=0.02, max_time=t_end, fmus=ship_small_fmus)
    half = int(default["dem_steps"][-1])
    assert steps["cosim"] == steps["osp"]        # the same FMUs, steps and parameters
    # frac 0.05 against the scene's 0.1: twice the DEM steps (the co-simulations round each
    # communication step up to whole DEM steps, the monolithic run does not)
    for mode in steps:
        assert steps[mode] == pytest.approx(2 * half, abs=3), mode


def test_one_description_wires_every_backend_alike(scene, ship_small_fmus):
    """Issue 30 part 2: the system is described once (ridge_cosim.ship_system.describe_ship_system);
    the fmpy network (also what libcosim and the SSP are written from) and the monolithic
    system hold its connections and parameters, and the coupling's FMU options are the only
    difference between couplings. Without hydrostatics the body's heave and pitch are held in
    both (the one rule, models.system.HELD_WITHOUT_HYDROSTATICS)."""
    import dataclasses

    from ridge_cosim.ship_system import describe_ship_system, monolithic_system
    from models.system import HELD_WITHOUT_HYDROSTATICS
    for coupling, extrapolation in (("gauss-seidel", False), ("jacobi", False),
                                    ("jacobi", True)):
        system = describe_ship_system(scene, coupling=coupling, extrapolation=extrapolation)
        net = system.network(ship_small_fmus)
        assert list(net.instances) == list(system.components) == [
            "ship", "hydrostatics", "level_ice", "propeller", "ridge"]
        assert net._links == [(*a.split(".", 1), *b.split(".", 1))
                              for a, b in system.connections]
        assert net.instances["ridge"].parameters == dict(
            motion=system.motion, frac=scene.ridge.frac, sleep_speed=scene.ridge.sleep_speed,
            contact_reuse=scene.ridge.contact_reuse)
        jacobi = coupling == "jacobi" and not extrapolation
        assert net.instances["level_ice"].parameters["input_extrapolation"] is jacobi
    bare = dataclasses.replace(scene, scene=dataclasses.replace(
        scene.scene, effects=("level_ice", "propeller")))
    system = describe_ship_system(bare)
    mono = monolithic_system(bare, h=0.01, description=system)
    assert list(mono.components) == list(system.components) == ["ship", "level_ice",
                                                                  "propeller"]
    assert sorted(mono._links.items()) == sorted(
        (tuple(b.split(".", 1)), tuple(a.split(".", 1))) for a, b in system.connections)
    for key, value in HELD_WITHOUT_HYDROSTATICS.items():
        assert system.parameters["ship"][key] == value == mono.components["ship"].p[key]
    assert mono._drivers == {("propeller", "n"): system.inputs["propeller.n"]}


@pytest.mark.parametrize("option, value, problem", [
    ("--frac", "0", "0 is out of range; expected a number in (0, 1]"),
    ("--sleep-speed", "nan", "got non-finite value nan; expected a number in [0, 1] m/s"),
    ("--contact-reuse", "2", "2 is out of range; expected a number in [0, 1]"),
])
def test_engine_settings_are_checked_once_by_the_scene_s_field_specs(tmp_path, capsys, option,
                                                                     value, problem):
    """--frac / --sleep-speed / --contact-reuse: the [ridge] field spec's range (issue 30 part
    4: one check, dem_core.config.scene.check_engine_settings), in one line naming the option, before
    any file is read or written; run_ship's keywords by the same spec, naming the field."""
    from dem_core.config.scene import SceneError
    from ridge_cli import main as cli
    assert cli.main(["ship", str(SCENE), "-q", "-o", str(tmp_path / "o.csv"), option,
                     value]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"ridge ship: error: {option}: {problem}"
    assert list(tmp_path.iterdir()) == []
    name = option[2:].replace("-", "_")
    with pytest.raises(SceneError, match=rf"^ridge\.{name}: "):
        run_ship(load_scene(SCENE), RIDGE, max_time=0.01, **{name: float(value)})
