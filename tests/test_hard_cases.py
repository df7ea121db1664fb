"""Hard cases of the ship system (issue 15 §2): a communication step far too large is reported
as unstable with its cause and the error-controlled master recovers; a ship going astern; a
ship ramming the ridge at 2 m/s stays finite and gains no energy beyond the work done."""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from cosim.master import CosimError
from cosim.ship_run import run_ship
from dem_core.scene import parse_scene

REPO_ROOT = Path(__file__).resolve().parent.parent
SCENE = REPO_ROOT / "scenes" / "ship_small.toml"
RIDGE = REPO_ROOT / "scenes" / "ridges" / "ship_small.npz"


def small_ship(*, ridge=True, **ship):
    data = tomllib.loads(SCENE.read_text())
    if not ridge:
        data["scene"]["effects"] = [e for e in data["scene"]["effects"] if e != "ridge_contact"]
    data["ship"].update(ship)
    return parse_scene(data, base_dir=SCENE.parent, source=SCENE)


@pytest.fixture(scope="module")
def released_heave():
    """The ship released 5 cm below its floating position, open water (no DEM): undamped heave
    and pitch, period about 1.1 s."""
    scene = small_ship(ridge=False, initial_position=[-2.3, 0.6, -0.17], max_time=10.0)
    return scene, run_ship(scene, None, mode="monolithic", max_time=6.0, output_every=1)


@pytest.mark.parametrize("step", [0.2, 0.5])
def test_too_large_communication_step_is_reported_unstable(released_heave, step):
    scene, _ = released_heave
    with pytest.raises(CosimError, match=r"unstable: ship\.state\.\w+ .*communication step is "
                                         r"too large"):
        run_ship(scene, None, mode="cosim", step=step, max_time=10.0)


def test_a_resolved_step_is_not_flagged_and_follows_the_reference(released_heave):
    scene, mono = released_heave
    run = run_ship(scene, None, mode="cosim", step=0.02, max_time=6.0)
    z = np.interp(run["time"], mono["time"], mono["z"])
    assert np.max(np.abs(run["z"] - z)) < 0.005  # of a 0.05 m heave amplitude


def test_error_controlled_master_recovers_from_a_far_too_large_first_step(released_heave):
    scene, mono = released_heave
    run = run_ship(scene, None, mode="cosim", step=0.5, tolerance=0.05, max_time=6.0)
    assert run.info["rejected_steps"] > 0  # the 0.5 s steps were refused, then it went on
    z = np.interp(run["time"], mono["time"], mono["z"])
    assert np.all(np.isfinite(run["z"])) and np.max(np.abs(run["z"] - z)) < 0.01


def test_ship_going_astern_is_finite_and_braked_by_thrust_and_resistance():
    # going astern at 0.3 m/s with the propeller turning ahead (J < 0) in level ice, no DEM:
    # both the thrust and the resistance push forward (+x), so the ship slows, stops and turns
    scene = small_ship(ridge=False, initial_velocity=[-0.3, 0.0, 0.0], max_time=10.0)
    run = run_ship(scene, None, mode="monolithic", max_time=10.0)
    c = run.columns
    assert all(np.all(np.isfinite(c[k])) for k in c)
    assert c["level_ice_fx"][0] > 0.0 and c["propeller_fx"][0] > 0.0
    assert np.all(np.diff(c["vx"][c["vx"] < 0]) > 0)  # astern speed falls steadily
    crossing = np.flatnonzero(np.diff(np.sign(c["vx"])) > 0)
    assert crossing.size == 1  # through v = 0 exactly once, on to ahead
    k = crossing[0] + 1
    assert c["level_ice_fx"][k] < 0.0  # resistance turns with the velocity


def test_ship_ramming_at_2_m_s_gains_no_energy_beyond_the_work_done():
    """The rubble's kinetic plus gravity-buoyancy potential energy may grow by at most the work
    the hull does on it (drag, damping, friction only dissipate; the elastic energy stored in
    the contacts is positive)."""
    from dem_core.ridgefile import load_ridge
    from fmu_ridge.ridge_element import RidgeForceElement
    scene = small_ship(initial_velocity=[2.0, 0.0, 0.0])
    element = RidgeForceElement.from_scene(scene, load_ridge(RIDGE))
    x = -2.3
    element.set_inputs(hull__x=x, hull__y=0.6, hull__z=-0.12, hull__vx=2.0)
    element.initialize(0.0)
    sim = element.sim

    def energy():
        potential = sim.potential_energy()
        return sim.kinetic_energy() + potential["gravity"] + potential["buoyancy"]
    e0 = energy()
    dt = element.dem_dt_max
    work = 0.0
    previous = 0.0
    for k in range(700):  # 0.12 s: the bow 0.24 m into the rubble
        x += 2.0 * dt
        element["hull.x"] = x
        assert element.step(k * dt, dt), element.refusal_reason
        current = -element["force_end.fx"] * 2.0  # power of the hull on the rubble
        work += 0.5 * dt * (previous + current)
        previous = current
    assert element["force.fx"] < 0.0 and np.isfinite(element["dem_kinetic_energy"])
    gain = energy() - e0
    assert work > 0.0
    assert gain <= work * (1 + 1e-3) + 1e-9, (gain, work)
