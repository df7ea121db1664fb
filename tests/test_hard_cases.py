"""Hard cases of the ship system (issue 15 §2): a communication step far too large is reported
as unstable with its cause and the error-controlled master recovers; a ship going astern; a
ship ramming the ridge at 2 m/s stays finite and gains no energy beyond the work done."""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from cosim.master import CosimError
from dem_core.errors import SimulationError
from dem_core.simulation import Simulation, SimulationParameters
from dem_core.world import WorldBuilder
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


# ---------------------------------------------------------------- DEM engine hard cases
# Tiny worlds of Table 8 ice (Y = 90.9 kPa, 900 kg/m^3, μ 0.5) unless said otherwise; every
# case asserts a finite state, an energy bound and the physical sign against a closed form.

YOUNG_ICE = 9.09e4  # Table 8
RHO_ICE = 900.0
G = 9.81


def box(a, b, c):
    """Vertices of an a x b x c box centred at the origin (m)."""
    return np.array([[x, y, z] for x in (-a / 2, a / 2) for y in (-b / 2, b / 2)
                     for z in (-c / 2, c / 2)])


def rotation_taking(u, v):
    """Rotation matrix taking the unit vector u onto the unit vector v (u != -v)."""
    u = np.asarray(u, float) / np.linalg.norm(u)
    v = np.asarray(v, float) / np.linalg.norm(v)
    axis, c = np.cross(u, v), float(u @ v)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


def finite_state(world):
    return all(np.all(np.isfinite(a)) for a in (world.position, world.velocity,
                                                 world.quaternion, world.omega_body))


def wall_lc(world, body):
    """Lc of ``body`` against a plane (forces.characteristic_length, lc_factor 4)."""
    return 4.0 * world.lc_radius[body]


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5])
@pytest.mark.parametrize("damped", [False, True])
def test_pieces_created_overlapping_separate_with_at_most_their_elastic_energy(fraction, damped):
    """Two 10 x 10 x 2 cm ice boxes created overlapping by ``fraction`` of their volume along x
    (free fall, so only the contact acts on their relative motion). The elastic force
    F = Y V / Lc with V = A s (A the 10 x 2 cm face, s the depth) derives from the potential
    U0 = Y A s0^2 / (2 Lc): undamped they leave with exactly U0 as kinetic energy (energy
    conservation of the contact law), damped with less; never more, at any overlap up to half."""
    a, depth = 0.1, 0.1 * fraction
    wb = WorldBuilder()
    for x in (0.0, a - depth):
        wb.add_body(box(a, 0.1, 0.02), position=(x, 0.0, 0.0), density=RHO_ICE,
                    young_modulus=YOUNG_ICE, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(),
                     effects=("gravity", "damping") if damped else ("gravity",))
    r = world.lc_radius[0]
    lc = 4.0 * r * r / (r + r)
    u0 = YOUNG_ICE * (0.1 * 0.02) * depth ** 2 / (2.0 * lc)

    def energy():  # kinetic + gravity; the contact's elastic energy is U0 at the start
        return sim.kinetic_energy() + sim.potential_energy()["gravity"]
    e0 = energy()
    steps = 0
    while np.any(sim.pair_volume > 0.0) or steps == 0:
        sim.step(5)
        steps += 5
        assert steps < 500 and finite_state(world)
    released = energy() - e0
    assert world.velocity[0, 0] < 0.0 < world.velocity[1, 0]  # pushed apart along x
    assert world.velocity[0, 0] == pytest.approx(-world.velocity[1, 0], rel=1e-12)  # momentum
    assert np.all(np.abs(world.velocity[:, 1]) < 1e-12) and np.all(np.abs(world.omega_body) < 1e-9)
    assert released <= u0
    if damped:
        assert 0.5 * u0 < released < 0.95 * u0
    else:
        assert released == pytest.approx(u0, rel=1e-3)


def test_overlap_beyond_half_the_volume_is_refused_naming_the_cause():
    wb = WorldBuilder()
    for x in (0.0, 0.045):  # 55 % of each box
        wb.add_body(box(0.1, 0.1, 0.02), position=(x, 0.0, 0.0), density=RHO_ICE,
                    young_modulus=YOUNG_ICE, friction=0.5)
    with pytest.raises(SimulationError, match=r"particle 0 at t = 0 s: deep overlap \(its "
                                              r"overlap .* is 0\.55 of its volume, limit 0\.5\)"):
        Simulation(wb.build(), SimulationParameters(), effects=("gravity",)).step(1)


@pytest.mark.parametrize("young", [YOUNG_ICE, 5e9])
def test_ice_block_on_and_under_steel_plates_carries_its_weight_and_the_ice_sets_dt(young):
    """A 10 x 10 x 2 cm ice block (Table 8 ice, and a stiff 5 GPa variant) lands on a steel plate
    (200 GPa structure), then a second steel plate comes down and presses it. The pair takes
    the smaller modulus, so the ice sets dt: dt = frac sqrt(m / k), k = Y_ice A / Lc with Lc of
    the block and the plate (forces.characteristic_length), sqrt(200 GPa / Y) times the
    steel's step. At rest the plate carries the weight and the block sinks s = m g Lc / (Y A) into
    it; pressed, kinetic + gravity + elastic energy never exceeds the work of the top plate."""
    size, plate = (0.1, 0.1, 0.02), box(0.4, 0.4, 0.05)
    wb = WorldBuilder()
    wb.add_body(box(*size), position=(0.0, 0.0, 0.01), density=RHO_ICE, young_modulus=young,
                friction=0.5)
    low = wb.add_structure([plate], position=(0.0, 0.0, -0.025), young_modulus=200e9,
                           friction=0.2)
    top = wb.add_structure([plate], position=(0.0, 0.0, 0.2), young_modulus=200e9,
                           friction=0.2)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(normal_damping=2.0, tangential_damping=1.0),
                     effects=("gravity", "damping", "friction", "ridge_contact"))
    mass, area = RHO_ICE * np.prod(size), size[0] * size[1]
    r_block, r_plate = world.lc_radius[0], world.lc_radius[1]
    lc = 4.0 * r_block * r_plate / (r_block + r_plate)
    k = max(young * area / lc, 0.25 * young * lc)
    assert sim.dt == pytest.approx(0.1 * np.sqrt(mass / k), rel=1e-12)
    assert sim.dt > 2 * 0.1 * np.sqrt(mass * lc / (200e9 * area))  # not the steel's step

    def elastic():  # flat face contacts: U = Y V^2 / (2 A Lc)
        return young * float(np.sum(sim.pair_volume ** 2)) / (2.0 * area * lc)

    def energy():
        return sim.kinetic_energy() + sim.potential_energy()["gravity"] + elastic()
    e0 = energy()
    peak = -np.inf
    for _ in range(40):
        sim.step(15)
        peak = max(peak, energy() - e0)
    weight = mass * G
    force, _ = sim.structure_wrench(low)
    assert force[2] == pytest.approx(-weight, rel=1e-9) and np.all(np.abs(force[:2]) < 1e-9)
    sink = mass * G * lc / (young * area)
    assert 0.01 - world.position[0, 2] == pytest.approx(sink, rel=1e-6)
    assert peak <= 1e-12 * weight * 0.01 and finite_state(world)
    # the top plate comes down at the speed that presses 4 sink depths within 20 periods
    speed = 4.0 * sink / (20 * 2 * np.pi * sim.dt / 0.1)
    gap = 0.2 - 0.025 - (world.position[0, 2] + 0.01)
    sim.set_structure_motion(top, position=(0.0, 0.0, 0.2 - gap), velocity=(0.0, 0.0, -speed))
    e0, work, power, worst = energy(), 0.0, 0.0, -np.inf
    for _ in range(800):
        sim.step(1)
        now = sim.structure_wrench(top)[0][2] * speed  # the plate's power on the block
        work += 0.5 * sim.dt * (power + now)
        power = now
        gain = energy() - e0
        worst = max(worst, gain - work)
    assert worst <= 1e-12 * weight * sink and finite_state(world)
    # quasi-static press: both contacts take half the travel beyond the rest state, and the
    # top one the damping of eq. 8 at the relative speed speed/2
    travel = speed * 800 * sim.dt
    damping = 2.0 * np.sqrt(young * mass / lc ** 3) * area * speed / 2
    press = sim.structure_wrench(top)[0][2]  # the block pushes the top plate up
    assert press == pytest.approx(young * area / lc * travel / 2 + damping, rel=1e-3)
    assert sim.structure_wrench(low)[0][2] == pytest.approx(-(press + weight), rel=1e-3)
