"""DEM engine physics against closed forms and conservation laws (small, fast cases)."""
import math

import numpy as np
import pytest

from dem_core.engine.errors import SimulationError
from dem_core.engine.simulation import Simulation, SimulationParameters
from dem_core.engine.quaternion import quaternion_to_matrix
from dem_core.engine.world import WorldBuilder

from tests.support.bodies import box, incline_sim, two_block_scene
from tests.support.shipped import REPO_ROOT

G = 9.81


def test_floating_block_draft_and_heave_period():
    a, t, rho_i, rho_w = 0.1, 0.05, 900.0, 1000.0
    draft = rho_i / rho_w * t
    z_eq = t / 2 - draft
    wb = WorldBuilder()
    wb.add_body(box(a, a, t), position=(0, 0, z_eq + 0.002), density=rho_i, young_modulus=1e5,
                friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(dt=1e-3, water_density=rho_w),
                     effects=("gravity", "buoyancy"))  # no drag, no damping
    z = np.empty(1400)
    for k in range(z.size):
        sim.step(1)
        z[k] = world.position[0, 2]
    times = sim.dt * np.arange(1, z.size + 1)
    # centre of the undamped linear oscillation = hydrostatic equilibrium
    assert (z.max() + z.min()) / 2 == pytest.approx(z_eq, abs=1e-5 * t)
    assert t / 2 - (z.max() + z.min()) / 2 == pytest.approx(draft, rel=1e-4)
    # period from upward zero crossings of z - z_eq
    s = z - z_eq
    up = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0))
    crossings = times[up] - s[up] * sim.dt / (s[up + 1] - s[up])
    assert len(crossings) >= 3
    period = np.mean(np.diff(crossings))
    mass = rho_i * a * a * t
    expected = 2 * math.pi * math.sqrt(mass / (rho_w * G * a * a))
    assert period == pytest.approx(expected, rel=1e-3)


def test_block_at_rest_on_plane_carries_its_weight():
    wb = WorldBuilder()
    size = (0.1, 0.1, 0.02)
    wb.add_body(box(*size), position=(0.0, 0.0, 0.01), density=900.0, young_modulus=1e5,
                friction=0.5)
    wb.add_plane(normal=(0, 0, 1), point=(0, 0, 0), young_modulus=1e5, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(normal_damping=2.0, tangential_damping=1.0),
                     effects=("gravity", "damping", "friction"))
    sim.step(int(0.4 / sim.dt))
    weight = 900.0 * np.prod(size) * G
    reaction = sim.plane_reactions()[0]
    assert reaction[2] == pytest.approx(-weight, rel=1e-6)
    assert np.all(np.abs(reaction[:2]) < 1e-9 * weight)


def test_frictionless_undamped_collision_conserves_energy_and_momentum():
    wb = WorldBuilder()
    yaw = math.radians(25.0)
    q_b = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    wb.add_body(box(0.1, 0.08, 0.02), position=(0.0, 0.0, 0.0), density=900.0,
                young_modulus=1e5, friction=0.5, velocity=(0.2, 0.0, 0.0))
    wb.add_body(box(0.12, 0.06, 0.02), position=(0.125, 0.02, 0.0), orientation=q_b,
                density=900.0, young_modulus=1e5, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(), effects=())  # no damping, no friction
    mass = 1.0 / world.inverse_mass

    def momentum():
        p = (mass[:, None] * world.velocity).sum(axis=0)
        r = quaternion_to_matrix(world.quaternion)
        l_spin = np.einsum("bij,bj->bi", r, world.inertia * world.omega_body)
        l_orb = np.cross(world.position, mass[:, None] * world.velocity)
        return p, (l_spin + l_orb).sum(axis=0)

    e0 = sim.kinetic_energy()
    p0, l0 = momentum()
    touched = False
    for _ in range(2000):
        sim.step(5)
        touched |= bool(np.any(sim.pair_volume > 0))
        if touched and not np.any(sim.pair_volume > 0):
            break
    assert touched and not np.any(sim.pair_volume > 0)
    assert np.linalg.norm(world.velocity[1]) > 0.05  # a real collision happened
    assert abs(np.linalg.norm(world.omega_body[1])) > 0.01  # off-centre: B spins
    p1, l1 = momentum()
    assert sim.kinetic_energy() == pytest.approx(e0, rel=5e-3)
    assert np.linalg.norm(p1 - p0) < 5e-3 * np.linalg.norm(p0)
    assert np.linalg.norm(l1 - l0) < 5e-3 * np.linalg.norm(l0) + 1e-12


def _block_on_incline(theta_deg, mu, duration):
    sim, down = incline_sim(theta_deg, mu)
    world = sim.world
    n_steps = int(duration / sim.dt)
    samples = []
    for _ in range(10):
        sim.step(n_steps // 10)
        samples.append((sim.time, float(world.velocity[0] @ down),
                        float(world.position[0] @ down)))
    return np.array(samples)


def test_block_on_incline_sticks_below_friction_angle():
    mu = 0.5
    samples = _block_on_incline(20.0, mu, 0.5)  # tan 20° = 0.36 < mu
    assert abs(samples[-1, 1]) < 1e-3
    assert abs(samples[-1, 2] - samples[2, 2]) < 5e-4  # only elastic creep of the spring


def test_block_on_incline_slides_above_friction_angle_with_coulomb_acceleration():
    mu, theta = 0.5, 35.0
    samples = _block_on_incline(theta, mu, 0.5)
    t, v = samples[3:, 0], samples[3:, 1]
    accel = np.polyfit(t, v, 1)[0]
    th = math.radians(theta)
    assert accel == pytest.approx(G * (math.sin(th) - mu * math.cos(th)), rel=1e-2)


def _free_spin(omega_world, steps=4000, dt=1e-3):
    wb = WorldBuilder()
    wb.add_body(box(0.1, 0.06, 0.02), position=(0, 0, 0), density=900.0, young_modulus=1e5,
                friction=0.5, angular_velocity=omega_world)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(dt=dt), effects=())
    r = quaternion_to_matrix(world.quaternion[0])
    axis_body = r.T @ (np.asarray(omega_world) / np.linalg.norm(omega_world))
    main = int(np.argmax(np.abs(axis_body)))
    sign = np.sign(axis_body[main])

    def ang_mom():
        return quaternion_to_matrix(world.quaternion[0]) @ (world.inertia[0] * world.omega_body[0])

    l0, e0 = ang_mom(), sim.kinetic_energy()
    along = []
    for _ in range(100):
        sim.step(steps // 100)
        along.append(sign * world.omega_body[0, main] / np.linalg.norm(world.omega_body[0]))
    return np.array(along), l0, ang_mom(), e0, sim.kinetic_energy()


def test_torque_free_body_conserves_and_flips_about_intermediate_axis():
    # box 0.1 x 0.06 x 0.02: I_x < I_y < I_z, so y is the intermediate axis
    along, l0, l1, e0, e1 = _free_spin((1e-3, 10.0, 1e-3))
    assert np.linalg.norm(l1 - l0) < 1e-9 * np.linalg.norm(l0)
    assert e1 == pytest.approx(e0, rel=1e-4)
    assert along.min() < -0.9  # the spin axis flipped
    for omega in ((10.0, 1e-3, 1e-3), (1e-3, 1e-3, 10.0)):
        along, l0, l1, e0, e1 = _free_spin(omega)
        assert along.min() > 0.999  # stable about the minor and the major axis
        assert np.linalg.norm(l1 - l0) < 1e-9 * np.linalg.norm(l0)
        assert e1 == pytest.approx(e0, rel=1e-4)


def _pile_in_a_box(rubble, positions, side):
    """Table 8 ice pieces (μ 0.5, strongly damped) on a floor in a square box of ``side`` m."""
    young = 9.09e4  # Table 8 ice
    wb = WorldBuilder()
    wb.add_rubble(rubble, positions, density=900.0, young_modulus=young, friction=0.5)
    wb.add_plane(normal=(0, 0, 1), point=(0, 0, 0), young_modulus=young, friction=0.5)
    for nx, ny in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        wb.add_plane(normal=(nx, ny, 0), point=(-nx * side / 2, -ny * side / 2, 0),
                     young_modulus=young, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(normal_damping=2.0, tangential_damping=1.0),
                     effects=("gravity", "damping", "friction"))
    return world, sim


def test_rubble_pile_comes_to_rest():
    from dem_core import generate_rubble

    rubble = generate_rubble(200, 0.02, seed=3)
    # two layers on a grid spaced by the largest piece diagonal (no initial overlap), 5 mm apart
    spacing = float(np.max(np.hypot(rubble.aabb[:, 0], rubble.aabb[:, 1]))) + 0.005
    per_row = 10
    side = spacing * per_row
    idx = np.arange(200)
    layer, cell = idx // (per_row * per_row), idx % (per_row * per_row)
    pos = np.column_stack([(cell % per_row + 0.5) * spacing - side / 2,
                           (cell // per_row + 0.5) * spacing - side / 2,
                           0.0105 + 0.025 * layer])
    world, sim = _pile_in_a_box(rubble, pos, side)
    mass = 1.0 / world.inverse_mass
    potential_scale = float(np.sum(mass[100:]) * G * 0.005)  # the upper layer's 5 mm drop
    sim.step(int(0.05 / sim.dt))
    ke_early = sim.kinetic_energy()
    sim.step(int(0.35 / sim.dt))
    assert np.count_nonzero(sim.pair_volume > 0) > 50  # upper pieces rest on lower ones
    ke = sim.kinetic_energy()
    assert ke < 1e-3 * potential_scale
    assert ke < 1e-2 * ke_early
    assert np.all(world.position[:, 2] > 0.0)


def test_cached_separating_planes_change_no_contact():
    """The engine settles most apart pairs by a separating plane (a face's, or, where no face
    separates, an axis found by GJK) cached from the previous step (temporal coherence).
    During a short run of a two-layer pile whose upper layer is shifted by a quarter of the grid
    pitch (each upper piece rests on one lower piece, and its box overlaps neighbours it does
    not touch), the contact volumes must equal the full narrow phase run afresh on the same
    state, and both caches must have been used."""
    from dem_core import generate_rubble
    from dem_core.engine.overlap import make_batch_scratch, overlap_batch_kernel

    rubble = generate_rubble(72, 0.02, seed=5)
    spacing = float(np.max(rubble.aabb[:, :2])) + 0.002  # AABB-aligned as generated: no overlap
    per_row = 6
    side = spacing * (per_row + 0.5)
    idx = np.arange(72)
    layer, cell = idx // 36, idx % 36
    pos = np.column_stack([(cell % per_row + 0.5 + 0.25 * layer) * spacing - side / 2,
                           (cell // per_row + 0.5 + 0.25 * layer) * spacing - side / 2,
                           0.0105 + 0.021 * layer])
    world, sim = _pile_in_a_box(rubble, pos, side)
    g = world.geometry
    cached = touching = axes = 0
    for _ in range(4):
        sim.step(int(0.05 / sim.dt))
        m = sim.pair_a.size
        out = np.zeros(m), np.zeros((m, 3)), np.zeros((m, 3)), np.zeros(m)
        overlap_batch_kernel(sim.pair_a, sim.pair_b,
                             (sim.world_vertices, sim.world_face_normal, sim.world_face_d,
                              g.face_offset, g.loop_offset, g.loop_vertex, g.vert_offset),
                             make_batch_scratch(g, 2), tuple(out))
        np.testing.assert_array_equal(np.where(out[3] > 0.0, out[0], 0.0),
                                      np.where(sim.pair_volume > 0.0, sim.pair_volume, 0.0))
        cached += np.count_nonzero(sim._pair_separator >= 0)
        touching += np.count_nonzero(sim.pair_volume > 0)
        axes += np.count_nonzero(np.any(sim._pair_axis != 0.0, axis=1))
    assert cached >= 10 and touching >= 80 and axes >= 1, (cached, touching, axes)


def test_guard_stops_on_nan_with_particle_and_time():
    wb = WorldBuilder()
    for x in (0.0, 0.3):
        wb.add_body(box(0.1, 0.1, 0.02), position=(x, 0, 0), density=900.0, young_modulus=1e5,
                    friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(dt=1e-3), effects=("gravity",))
    sim.step(3)
    world.velocity[1, 2] = np.nan
    with pytest.raises(SimulationError) as info:
        sim.step(5)
    err = info.value
    assert err.particle == 1 and err.cause == "non-finite state"
    assert err.time == pytest.approx(4e-3)
    assert "particle 1" in str(err)


def test_guard_stops_on_deep_overlap():
    wb = WorldBuilder()
    wb.add_body(box(0.1, 0.1, 0.02), position=(0, 0, 0), density=900.0, young_modulus=1e5,
                friction=0.5)
    wb.add_body(box(0.05, 0.05, 0.02), position=(0.03, 0, 0), density=900.0, young_modulus=1e5,
                friction=0.5)  # 80 % of the small box inside the big one
    world = wb.build()
    sim = Simulation(world, SimulationParameters(max_overlap_fraction=0.3), effects=())
    with pytest.raises(SimulationError) as info:
        sim.step(1)
    err = info.value
    assert err.particle == 1 and err.cause == "deep overlap" and err.time == 0.0


def test_prescribed_structure_force_equals_extra_buoyancy_and_moment_arm():
    """A kinematic plate pushes a floating block down at constant slow speed: the force on the
    plate is the extra buoyancy rho_w g A (z_eq - z), the moment about its pose point r x F."""
    a, t, rho_i, rho_w = 0.1, 0.05, 900.0, 1000.0
    z_eq = t / 2 - rho_i / rho_w * t
    offset = 0.02  # block centre is 2 cm from the plate's pose point along x
    wb = WorldBuilder()
    wb.add_body(box(a, a, t), position=(offset, 0, z_eq), density=rho_i, young_modulus=1e6,
                friction=0.5)
    plate = wb.add_structure([box(0.3, 0.3, 0.02)], position=(0, 0, z_eq + t / 2 + 0.01),
                             young_modulus=200e9, friction=0.5, velocity=(0, 0, -0.01),
                             name="plate")
    world = wb.build()
    sim = Simulation(world, SimulationParameters(normal_damping=2.0, tangential_damping=1.0,
                                                 water_density=rho_w),
                     effects=("gravity", "buoyancy", "damping", "friction", "ridge_contact"))
    sim.step(int(0.3 / sim.dt))  # ~2 mm of push after first contact, steady motion
    z_block = world.position[0, 2]
    assert z_block < z_eq - 1e-3
    force, moment = sim.structure_wrench(plate)
    extra_buoyancy = rho_w * G * a * a * (z_eq - z_block)
    assert force[2] == pytest.approx(extra_buoyancy, rel=1e-2)
    assert np.all(np.abs(force[:2]) < 1e-6 * extra_buoyancy)
    # moment about the plate's pose point: the reaction acts over the block's top face centre
    arm = world.position[0] - world.struct_position[plate]
    assert moment[1] == pytest.approx(-arm[0] * force[2], rel=2e-2)
    mean_force, _ = sim.structure_wrench(plate, mean=True)
    assert 0.0 < mean_force[2] < force[2] * 1.01  # the push grew during the call
    # the plate itself followed its prescribed motion exactly
    assert world.struct_position[plate, 2] == pytest.approx(z_eq + t / 2 + 0.01 - 0.01 * sim.time,
                                                            abs=1e-12)


def test_save_restore_continues_bit_for_bit():
    samples = []
    wb = WorldBuilder()
    wb.add_body(box(0.1, 0.1, 0.02), position=(0, 0, 0.0099), density=900.0, young_modulus=1e5,
                friction=0.5, velocity=(0.05, 0.0, 0.0))
    wb.add_body(box(0.05, 0.05, 0.02), position=(0.01, 0.0, 0.0297), density=900.0,
                young_modulus=1e5, friction=0.5)
    wb.add_plane(normal=(0, 0, 1), point=(0, 0, 0), young_modulus=1e5, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(), effects=("gravity", "damping", "friction"))
    sim.step(100)
    assert np.any(sim.pair_volume > 0) and np.any(sim.pair_spring != 0)
    saved = sim.save_state()
    for _ in range(2):
        sim.restore_state(saved)
        sim.step(100)
        samples.append((world.position.copy(), world.omega_body.copy(), sim.pair_spring.copy()))
    for first, second in zip(*samples):
        assert np.array_equal(first, second)


def _two_block_run(world, threads):
    """150 steps of the two-block scene at ``threads`` numba threads (3 chunks per thread)."""
    import numba

    saved = numba.get_num_threads()
    try:
        numba.set_num_threads(threads)
        sim = Simulation(world, SimulationParameters(n_chunks=3 * threads),
                         effects=("gravity", "damping", "friction"))
        sim.step(150)
        return world.position.copy(), world.quaternion.copy(), sim.force.copy()
    finally:
        numba.set_num_threads(saved)


_TWO_THREAD_SCRIPT = """
import importlib.util, sys
import numpy as np
sys.path.insert(0, sys.argv[3])   # the repository root: tests.support.bodies
spec = importlib.util.spec_from_file_location("physics_tests", sys.argv[1])
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
np.savez(sys.argv[2], *module._two_block_run(module.two_block_scene(), 2))
"""


def test_results_do_not_depend_on_thread_count_or_file_round_trip(tmp_path):
    import io
    import os
    import subprocess
    import sys

    import numba

    reference = two_block_scene()
    buffer = io.BytesIO()
    np.savez(buffer, **reference.to_arrays())
    buffer.seek(0)
    with np.load(buffer, allow_pickle=False) as data:
        loaded = type(reference).from_arrays(dict(data))
    one_thread = _two_block_run(reference, 1)
    if numba.config.NUMBA_NUM_THREADS >= 2:
        two_threads = _two_block_run(loaded, 2)
    else:  # this process was limited to one thread: run the two-thread case in a child
        out = tmp_path / "two_threads.npz"
        env = dict(os.environ, NUMBA_NUM_THREADS="2")
        subprocess.run([sys.executable, "-c", _TWO_THREAD_SCRIPT, __file__, str(out),
                        str(REPO_ROOT)], env=env, check=True, timeout=600)
        with np.load(out) as data:
            two_threads = tuple(data[f"arr_{k}"] for k in range(3))
    for first, second in zip(one_thread, two_threads):
        assert np.array_equal(first, second)


def test_submerged_block_reaches_drag_terminal_velocity_and_spin_decays():
    a, t, rho_i, rho_w, cd = 0.1, 0.02, 900.0, 1000.0, 2.0
    wb = WorldBuilder()
    wb.add_body(box(a, a, t), position=(0, 0, -0.6), density=rho_i, young_modulus=1e5,
                friction=0.5, angular_velocity=(0.0, 0.0, 5.0))
    world = wb.build()
    # velocity-dependent forces see the half-step velocity (first order in them): dt well
    # below the spin-down time I / (c ω0) ~ 0.18 s
    sim = Simulation(world, SimulationParameters(dt=2.5e-4, water_density=rho_w,
                                                 drag_coefficient=cd),
                     effects=("gravity", "buoyancy", "drag"))
    sim.step(6000)
    volume = a * a * t
    mean_area = (2 * a * a + 4 * a * t) / 4  # Cauchy: mean projected area = surface / 4
    terminal = math.sqrt((rho_w - rho_i) * volume * G / (0.5 * rho_w * cd * mean_area))
    assert world.position[0, 2] < -0.1  # still fully submerged
    assert world.velocity[0, 2] == pytest.approx(terminal, rel=1e-3)
    # rotational drag: I dω/dt = -c ω², c = ½ ρ_w C_d A_av r³  ->  ω = ω0 / (1 + c ω0 t / I)
    r = (3 * volume / (4 * math.pi)) ** (1 / 3)
    c = 0.5 * rho_w * cd * mean_area * r ** 3
    inertia_z = rho_i * volume * (a * a + a * a) / 12
    expected = 5.0 / (1 + c * 5.0 * sim.time / inertia_z)
    assert np.linalg.norm(world.omega_world()[0]) == pytest.approx(expected, rel=1e-3)


def test_guard_stops_on_deep_overlap_with_a_plane():
    wb = WorldBuilder()
    wb.add_body(box(0.1, 0.1, 0.02), position=(0.5, 0, 0.0), density=900.0, young_modulus=1e5,
                friction=0.5)  # centred on the floor plane: half of it inside the solid
    wb.add_plane(normal=(0, 0, 1), point=(0, 0, 0), young_modulus=1e5, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(max_overlap_fraction=0.3), effects=())
    with pytest.raises(SimulationError) as info:
        sim.step(1)
    assert info.value.particle == 0 and info.value.cause == "deep overlap"
    assert "0.5" in info.value.detail
