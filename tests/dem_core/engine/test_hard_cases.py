"""Hard cases (issue 15 §2). Ship system: a communication step far too large is reported as
unstable with its cause and the error-controlled master recovers; a ship going astern; a ship
ramming the ridge at 2 m/s stays finite and gains no energy beyond the work done; the ridge
element refuses non-finite hull inputs. DEM engine (tiny worlds, closed forms): pieces created
overlapping up to half their volume, steel plates on soft and stiff ice, a piece exactly on the
waterline, pieces exactly face to face, a piece on a structure's vertex or edge, tiny rubble and
1:50 slivers. The long variants (and the ship stopping in the ridge, ~1 min) are in
benchmarks/hard_cases.py."""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from ridge_cosim.master import CosimError
from dem_core.engine.errors import SimulationError
from dem_core.engine.quaternion import quaternion_to_matrix
from dem_core.engine.simulation import Simulation, SimulationParameters
from dem_core.engine.world import WorldBuilder
from ridge_cosim.ship_run import run_ship
from dem_core.config.scene import parse_scene
from tests.support.shipped import SHIP_SMALL_SCENE, SHIP_SMALL_RIDGE

SCENE = SHIP_SMALL_SCENE
RIDGE = SHIP_SMALL_RIDGE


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
    from dem_core.io.ridgefile import load_ridge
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


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5])
@pytest.mark.parametrize("damped", [False, True])
def test_pieces_created_overlapping_separate_with_at_most_their_elastic_energy(fraction, damped):
    """Two 10 x 10 x 2 cm ice boxes created overlapping by ``fraction`` of their volume along x
    (free fall, so only the contact acts on their relative motion). The elastic force
    F = Y V / Lc with V = A s (A the 10 x 2 cm face, s the depth) derives from the potential
    U0 = Y A s0^2 / (2 Lc): undamped they leave with exactly U0 as kinetic energy (energy
    conservation of the contact law), damped (eq. 8, γ_n 0.2) with what the 1-DOF law
    integrated by scipy gives, less; never more, at any overlap up to half."""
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
    if damped:  # the 1-DOF contact law integrated by scipy: m_red s'' = -max(k s + c s', 0)
        from scipy.integrate import solve_ivp
        m_red = RHO_ICE * a * 0.1 * 0.02 / 2
        k = YOUNG_ICE * 0.1 * 0.02 / lc
        c = 0.2 * np.sqrt(YOUNG_ICE * m_red / lc ** 3) * 0.1 * 0.02  # eq. 8, dV/dt = A s'

        def apart(_, y):
            return y[0]
        apart.terminal = True
        ode = solve_ivp(lambda _, y: [y[1], -max(k * y[0] + c * y[1], 0.0) / m_red], (0, 1),
                        [depth, 0.0], events=apart, rtol=1e-11, atol=1e-14)
        expected = 0.5 * m_red * ode.y_events[0][0][1] ** 2
        # explicit damping on the step's velocity is first order in ω dt = frac = 0.1: 0.24 %
        assert released == pytest.approx(expected, rel=5e-3) and expected < 0.9 * u0
    else:
        assert released == pytest.approx(u0, rel=1e-3)


def test_pieces_created_overlapping_in_a_weightless_world_separate_without_a_refusal():
    """No gravity, at rest: the guard's speed reference is standard gravity's free fall across
    the scene (not 0 m/s), so the contact may push the pieces apart; momentum stays zero."""
    wb = WorldBuilder()
    for x in (0.0, 0.07):                      # 30 % overlap
        wb.add_body(box(0.1, 0.1, 0.02), position=(x, 0.0, 0.0), density=RHO_ICE,
                    young_modulus=YOUNG_ICE, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(), effects=("damping",))
    assert sim.speed_limit() > 20.0 * np.sqrt(2 * 9.8 * 1.0) * 0.99
    sim.step(400)
    assert not np.any(sim.pair_volume > 0.0) and finite_state(world)
    assert world.velocity[0, 0] < 0.0 < world.velocity[1, 0]
    assert world.velocity[0, 0] == pytest.approx(-world.velocity[1, 0], rel=1e-12)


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
    the block and the plate (contact_law.characteristic_length), sqrt(200 GPa / Y) times the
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


def test_piece_exactly_on_the_waterline_has_continuous_buoyancy_and_floats_at_its_draft():
    """Submerged volume of a box with its bottom or its top face exactly on the waterline and a
    hair either side is the prism A x depth (0 and V exactly at the faces), and of a tilted
    rubble polygon with a vertex exactly on it the convex hull (scipy) of its part below z = 0. Dropped
    from rest with its bottom face on the waterline, undamped, a 5 cm ice box sinks until the
    buoyancy work equals the weight's (fully submerged on the way: bottom depth
    D = ρ_w t / (2 (ρ_w - ρ_i)) = 0.25 m), comes back exactly to the waterline, and with drag
    settles at the draft ρ_i/ρ_w t."""
    import trimesh
    from scipy.spatial import ConvexHull
    from dem_core import generate_rubble
    a, t = 0.1, 0.05
    wb = WorldBuilder()
    wb.add_body(box(a, a, t), position=(0.0, 0.0, t / 2), density=RHO_ICE,
                young_modulus=YOUNG_ICE, friction=0.5)
    piece = generate_rubble(1, 0.0415, seed=2).pieces[0]
    tilt = rotation_taking((0.2, -0.3, 1.0), (0.0, 0.0, 1.0))
    tilted = piece.vertices @ tilt.T
    wb.add_body(tilted, position=(1.0, 0.0, 0.0), density=RHO_ICE, young_modulus=YOUNG_ICE,
                friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(), effects=("gravity", "buoyancy"))
    base = world.position.copy()
    for bottom in (0.0, 1e-12, -1e-12, -0.02, -t + 1e-12, -t, -t - 1e-12):
        world.position[0, 2] = bottom + t / 2
        sim.potential_energy()  # evaluates the submerged volumes
        assert sim.sub_volume[0] == pytest.approx(a * a * min(max(-bottom, 0.0), t),
                                                  rel=1e-9, abs=1e-15)
        if bottom in (0.0, -t):
            assert sim.sub_volume[0] == (0.0 if bottom == 0.0 else world.volume[0])
    edges = trimesh.Trimesh(tilted, piece.faces).edges_unique
    low = float(tilted[:, 2].min())
    for shift in (-low, -low - 0.004, -low - 0.02):  # lowest vertex on the line, below it
        world.position[1] = (1.0, 0.0, shift)
        sim.potential_energy()
        v = tilted + (0.0, 0.0, shift)
        # the part below z = 0: hull of the vertices below and the edges' crossings
        p, q = v[edges[:, 0]], v[edges[:, 1]]
        cross = (p[:, 2] < 0) != (q[:, 2] < 0)
        s = p[cross, 2] / (p[cross, 2] - q[cross, 2])
        points = np.vstack([v[v[:, 2] <= 0], p[cross] + s[:, None] * (q[cross] - p[cross])])
        expected = ConvexHull(points).volume if len(points) > 3 and np.ptp(points[:, 2]) > 0 \
            else 0.0
        assert sim.sub_volume[1] == pytest.approx(expected, rel=1e-9, abs=1e-18)
    world.position[...] = base

    # dropped from the waterline, undamped: turning depth and return from the energy balance
    wb = WorldBuilder()
    wb.add_body(box(a, a, t), position=(0.0, 0.0, t / 2), density=RHO_ICE,
                young_modulus=YOUNG_ICE, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(), effects=("gravity", "buoyancy"))

    def energy():
        p = sim.potential_energy()
        return sim.kinetic_energy() + p["gravity"] + p["buoyancy"]
    e0, deepest, drop = energy(), 0.0, RHO_ICE * a * a * t * G * 0.25
    for _ in range(1600):
        sim.step(1)
        deepest = min(deepest, world.position[0, 2] - t / 2)
        assert abs(energy() - e0) < 1e-4 * drop
        if world.velocity[0, 2] > 0 and world.position[0, 2] - t / 2 > -1e-3:
            break
    assert deepest == pytest.approx(-1000.0 * t / (2 * (1000.0 - RHO_ICE)), rel=1e-3)
    highest = -np.inf
    for _ in range(int(0.2 / sim.dt)):  # over the top: back to the waterline and no higher
        sim.step(1)
        highest = max(highest, world.position[0, 2] - t / 2)
    assert abs(highest) < 1e-4 * t and finite_state(world)


def test_floating_from_the_waterline_with_drag_settles_at_the_draft():
    a, t = 0.1, 0.05
    wb = WorldBuilder()
    wb.add_body(box(a, a, t), position=(0.0, 0.0, t / 2), density=RHO_ICE,
                young_modulus=YOUNG_ICE, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(), effects=("gravity", "buoyancy", "drag"))
    z = []
    for _ in range(8000):
        sim.step(1)
        z.append(world.position[0, 2])
    z = np.array(z[-450:])  # the last 0.45 s, one heave period (0.43 s), amplitude ~1 mm
    assert (z.max() + z.min()) / 2 == pytest.approx(t / 2 - RHO_ICE / 1000.0 * t, abs=1e-3 * t)


def test_pieces_exactly_face_to_face_overlap_continuously_along_the_face_normal():
    """Degenerate clipping: two 10 x 10 x 2 cm boxes face to face with all four side faces
    coplanar. The overlap at depth s is the prism A s (A = 10 x 2 cm) down to s = 0 exactly,
    with the face normal and area A; touching exactly is a clean zero; in a simulation the
    touching pair at rest stays put with zero force and no NaN, and pressed by s = 1 µm it is
    pushed apart along x only."""
    from dem_core import overlap
    a = box(0.1, 0.1, 0.02)
    area = 0.1 * 0.02
    for depth in (0.0, 1e-13, 1e-9, 1e-6, 1e-3, 0.05):
        r = overlap(a, a + (0.1 - depth, 0.0, 0.0))
        assert np.isfinite(r.volume) and np.all(np.isfinite(r.normal))
        assert abs(r.volume - area * depth) <= 1e-12 * area * 0.1 + 1e-9 * area * depth
        if r.volume > 0.0:
            assert np.array_equal(r.normal, [1.0, 0.0, 0.0])
            assert r.area == pytest.approx(area, rel=1e-9)
            assert r.centroid == pytest.approx([0.05 - depth / 2, 0.0, 0.0], abs=1e-12)
        else:
            assert r.area == 0.0
    for depth, young in ((0.0, YOUNG_ICE), (1e-6, YOUNG_ICE)):
        wb = WorldBuilder()
        for x in (0.0, 0.1 - depth):
            wb.add_body(a, position=(x, 0.0, 0.0), density=RHO_ICE, young_modulus=young,
                        friction=0.5)
        world = wb.build()
        # free fall: the relative motion is the contact's alone (the guard's speed reference
        # needs a load: with no gravity and bodies at rest its limit is 0 m/s)
        sim = Simulation(world, SimulationParameters(), effects=("gravity", "damping",
                                                                  "friction"))
        sim.step(20)
        assert finite_state(world)
        v = world.velocity - world.velocity.mean(axis=0)  # relative to the free fall
        if depth == 0.0:
            assert np.all(v == 0.0) and np.all(sim.pair_force == 0.0)
        else:
            assert v[0, 0] < 0.0 < v[1, 0]
            assert np.all(np.abs(v[:, 1:]) < 1e-15) and np.all(np.abs(world.omega_body) < 1e-12)
            mass = RHO_ICE * 0.1 * 0.1 * 0.02
            relative = 0.5 * mass * np.sum(v ** 2)
            assert 0.0 < relative <= young * area * depth ** 2 / (2 * 2 * world.lc_radius[0])


def cube_on_point(kind, side=0.05):
    """Vertices of a steel cube standing on a vertex (body diagonal vertical) or on an edge
    (edge along x), its lowest point at the origin."""
    v = box(side, side, side)
    if kind == "vertex":
        v = v @ rotation_taking((1, 1, 1), (0, 0, -1)).T
    else:
        c = s = np.sqrt(0.5)
        v = v @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]]).T
    return v - (0.0, 0.0, v[:, 2].min())


@pytest.mark.parametrize("kind", ["vertex", "edge"])
def test_piece_touching_a_structure_vertex_or_edge_only(kind):
    """A steel cube (5 cm, 200 GPa) pressing a vertex or an edge into the top face of an ice
    block: overlap volume of the cut corner (√3/2 s^3) or wedge (L s^2), normal the block's face
    normal, contact area the cut triangle (3√3/2 s^2) or strip (2 L s). Then the block falls
    under gravity onto the same cube held vertex/edge up, 1 cm off centre: the force on the
    cube stays finite and points down (never pulls), the block tips off the point, and kinetic
    + gravity energy never exceeds the start (the contact's elastic energy is >= 0, damping and
    friction only remove energy)."""
    from dem_core import overlap
    block = box(0.1, 0.1, 0.02)
    cube = cube_on_point(kind)
    length = 0.05
    for depth in (0.0, 1e-9, 1e-4, 1e-3, 4e-3):
        r = overlap(block, cube + (0.011, -0.007, 0.01 - depth))
        if kind == "vertex":
            volume, area = np.sqrt(3) / 2 * depth ** 3, 3 * np.sqrt(3) / 2 * depth ** 2
        else:
            volume, area = length * depth ** 2, 2 * length * depth
        assert r.volume == pytest.approx(volume, rel=1e-9, abs=1e-18)  # 0 below s ~ 1e-9 m
        if depth >= 1e-4:
            assert r.area == pytest.approx(area, rel=1e-9)
            assert r.normal == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)
    # the block dropped on the point, 1 cm off its centre in x and y
    wb = WorldBuilder()
    wb.add_body(block, position=(0.01, 0.01, 0.0105), density=RHO_ICE, young_modulus=YOUNG_ICE,
                friction=0.5)
    flipped = cube * (1.0, 1.0, -1.0)  # point up at z = 0
    s = wb.add_structure([flipped], position=(0.0, 0.0, 0.0), young_modulus=200e9,
                         friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(),
                     effects=("gravity", "damping", "friction", "ridge_contact"))

    def energy():
        return sim.kinetic_energy() + sim.potential_energy()["gravity"]
    e0, worst, touched = energy(), -np.inf, 0
    for _ in range(600):
        sim.step(1)
        worst = max(worst, energy() - e0)
        force = sim.structure_wrench(s)[0]
        assert np.all(np.isfinite(force))
        assert force[2] <= 0.0  # never pulls (damping only cancels the elastic force)
        touched += force[2] < 0.0  # the block pushes the cube down
    assert touched > 50 and finite_state(world)
    assert worst <= 1e-9 * e0
    tilt = np.degrees(np.arccos(min(1.0, abs(quaternion_to_matrix(world.quaternion[0])[2, 2]))))
    assert tilt > 5.0  # tipped off the point, away from the centre


def test_tiny_rubble_and_slivers_set_the_time_step_and_rest_finite_on_the_floor():
    """The smallest and the largest of 1000 Table 10 polygon pieces (the beta tails), a median
    one, a 1:50 needle (10 x 0.2 x 0.2 cm) and a 1:50 plate (10 x 10 x 0.2 cm) dropped 1 mm onto
    a floor, the tiny piece onto the big one. The step is at most frac sqrt(m/k) of each body
    against the floor, m and the face area from trimesh (independent of the engine's mass
    code), k = max(Y A / Lc, 0.25 Y Lc), Lc = 4 r; the needle sets it. At rest the floor
    carries the total weight, and kinetic + gravity energy never exceeds the start."""
    import trimesh
    from dem_core import generate_rubble
    from dem_core.engine.limits import time_step_sliver
    rubble = generate_rubble(1000, 0.0415, seed=5)
    order = np.argsort(rubble.volume)
    shapes = [rubble.pieces[i].vertices for i in (order[-1], order[500], order[0])]
    shapes += [box(0.1, 0.002, 0.002), box(0.1, 0.1, 0.002)]
    half = [float(-v[:, 2].min()) for v in shapes]
    places = [(0.0, 0.0, half[0] + 1e-3), (0.3, 0.0, half[1] + 1e-3),
              (0.0, 0.0, 2 * half[0] + half[2] + 2e-3), (0.0, 0.3, half[3] + 1e-3),
              (0.3, 0.3, half[4] + 1e-3)]
    wb = WorldBuilder()
    for v, at in zip(shapes, places):
        wb.add_body(v, position=at, density=RHO_ICE, young_modulus=YOUNG_ICE, friction=0.5)
    wb.add_plane(normal=(0, 0, 1), point=(0, 0, 0), young_modulus=YOUNG_ICE, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(normal_damping=2.0, tangential_damping=1.0),
                     effects=("gravity", "damping", "friction"))
    own = []
    for v in shapes:
        mesh = trimesh.convex.convex_hull(v)
        mass = RHO_ICE * mesh.volume
        normals = np.round(mesh.face_normals, 9)
        faces = {}
        for n, a in zip(map(tuple, normals), mesh.area_faces):
            faces[n] = faces.get(n, 0.0) + a  # the polygon faces of the triangulation
        lc = 4.0 * (3.0 * mesh.volume / (4.0 * np.pi)) ** (1 / 3)
        k = max(YOUNG_ICE * max(faces.values()) / lc, 0.25 * YOUNG_ICE * lc)
        own.append(0.1 * np.sqrt(mass / k))
    assert sim.dt <= min(own) * (1 + 1e-9)
    assert int(np.argmin(own)) == 3 and own[0] / own[3] > 5  # the needle, well below the big
    assert time_step_sliver(sim) is None  # within the 100x of the sliver warning
    e0, worst = sim.kinetic_energy() + sim.potential_energy()["gravity"], -np.inf
    for _ in range(200):
        sim.step(30)
        worst = max(worst, sim.kinetic_energy() + sim.potential_energy()["gravity"] - e0)
        assert finite_state(world)
    weight = G * np.sum(1.0 / world.inverse_mass)
    assert worst <= 1e-12 * weight
    assert -sim.plane_reactions()[0][2] == pytest.approx(weight, rel=1e-4)
    assert sim.kinetic_energy() < 1e-9 * weight * 1e-3  # at rest
    assert np.all(world.position[:, 2] > 0.0)  # nobody went through the floor


def test_ridge_element_refuses_every_non_finite_hull_input_and_goes_on():
    """tests/test_ridge_fmu.py sends NaN/inf in hull.x through the FMU; here every one of the
    twelve hull inputs, NaN and inf, at the force element the FMU wraps: the step is refused
    with the cause, nothing changes, and a valid retry is accepted."""
    from dem_core.io.ridgefile import load_ridge
    from fmu_ridge.ridge_element import RidgeForceElement
    element = RidgeForceElement.from_scene(small_ship(), load_ridge(RIDGE))
    element.set_inputs(hull__x=-2.3, hull__y=0.6, hull__z=-0.12, hull__vx=0.37)
    element.initialize(0.0)
    dt = element.dem_dt_max
    assert element.step(0.0, dt)
    good = {name: element[f"hull.{name}"] for name in
            ("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz")}
    before = (element.sim.save_state(), element["force.fx"], element.time)
    for name in good:
        for bad in (math.nan, math.inf, -math.inf):
            element[f"hull.{name}"] = bad
            assert not element.step(element.time, dt)
            assert "non-finite hull input state" in element.refusal_reason
            element[f"hull.{name}"] = good[name]
    state, fx, t = before
    assert element.time == t and element["force.fx"] == fx
    assert all(np.array_equal(a, element.sim.save_state()[k]) for k, a in state.items()
               if isinstance(a, np.ndarray))
    assert element.step(element.time, dt) and np.isfinite(element["force.fx"])
