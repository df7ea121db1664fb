"""Contact reuse (SimulationParameters.contact_reuse, issue 14 item 3): the reused overlap is the
exact one to first order in the pair's motion (checked against the exact intersection,
dem_core.engine.overlap.overlap), a tolerance nothing meets is bit-identical to reuse off, a plate
pressing a pile meets the same resistance, and runs are bit-identical across thread counts and
through a save/restore."""
import time

import numba
import numpy as np
import pytest

from dem_core.engine.overlap import overlap
from dem_core.engine.quaternion import quaternion_from_euler_zyx, quaternion_to_matrix
from dem_core.engine.simulation import Simulation, SimulationParameters
from dem_core.engine.world import WorldBuilder
from tests.support.bodies import cube, pile, press, state_arrays

SIDE = 0.02
YOUNG = 9.09e4


def _pressed_pair(tolerance):
    """Cube a at the origin and a tilted cube b pushed 2 mm into it from above (vertex and
    edges into a's top face, a generic contact), weightless and at rest."""
    wb = WorldBuilder()
    wb.add_body(cube(SIDE), position=(0.0, 0.0, 0.0), density=900.0, young_modulus=YOUNG, friction=0.5)
    q = quaternion_from_euler_zyx(0.3, 0.5, 0.2)
    lowest = float(np.min((cube(SIDE) @ quaternion_to_matrix(q).T)[:, 2]))
    wb.add_body(cube(SIDE), position=(0.001, -0.002, SIDE / 2 - lowest - 0.002),
                orientation=q, density=900.0, young_modulus=YOUNG, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(gravity=(0.0, 0.0, 0.0),
                                                 contact_reuse=tolerance),
                     effects=("ridge_contact",))
    return world, sim


def _world_vertices(sim, body):
    """The cube's corners at the body's current pose, world frame (m)."""
    w = sim.world
    return w.position[body] + cube(SIDE) @ quaternion_to_matrix(w.quaternion[body]).T


def test_the_reused_overlap_is_the_exact_one_to_first_order_in_the_motion():
    world, sim = _pressed_pair(1.0)
    pose = [world.position.copy(), world.quaternion.copy()]
    # the forces of the initial pose were intersected exactly: the reference
    v0 = overlap(_world_vertices(sim, 0), _world_vertices(sim, 1)).volume
    sim.step(1)
    assert sim.reuse_reference_count == 1 and v0 > 0.0
    direction = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    errors = []
    for step in (4e-5, 2e-5, 1e-5):               # m, well inside the 2 mm overlap depth
        world.position[...] = pose[0]
        world.quaternion[...] = pose[1]
        world.velocity[...] = 0.0
        world.omega_body[...] = 0.0
        world.position[1] += step * direction
        sim.refresh()
        sim._compute_forces(time.perf_counter(), 0.0)
        assert sim.reused_pair_count == 1
        exact = overlap(_world_vertices(sim, 0), _world_vertices(sim, 1)).volume
        assert abs(exact - v0) > 1e-3 * v0          # the motion changes the overlap
        errors.append(abs(float(sim.pair_volume[0]) - exact))
    # second order: halving the motion quarters the error
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.15)
    assert errors[1] / errors[2] == pytest.approx(4.0, rel=0.15)
    assert errors[0] < 1e-3 * v0


def test_beyond_the_tolerance_the_pair_is_intersected_exactly():
    world, sim = _pressed_pair(0.01)                # 1 % of the ~1 mm depth: 10 um
    pose = [world.position.copy(), world.quaternion.copy()]
    sim.step(1)
    world.position[...] = pose[0]
    world.quaternion[...] = pose[1]
    world.position[1, 2] += 1e-4                    # 0.1 mm: beyond it
    sim.refresh()
    sim._compute_forces(time.perf_counter(), 0.0)
    assert sim.reused_pair_count == 0
    exact = overlap(_world_vertices(sim, 0), _world_vertices(sim, 1)).volume
    assert sim.pair_volume[0] == pytest.approx(exact, rel=1e-12)


def test_a_tolerance_nothing_meets_is_bit_identical_to_reuse_off():
    _, off = pile(0.0)
    _, never = pile(0.0, contact_reuse=1e-300)
    off.step(1500)
    never.step(1500)
    assert never.reused_pair_count == 0
    for a, b in zip(state_arrays(off), state_arrays(never)):
        assert np.array_equal(a, b)


def test_a_plate_pressing_a_pile_with_reuse_meets_the_same_resistance():
    _, exact = pile(0.0)
    _, reuse = pile(0.0, contact_reuse=0.05)
    t_exact, f_exact = press(exact)
    t_reuse, f_reuse = press(reuse)
    np.testing.assert_array_equal(t_exact, t_reuse)
    assert reuse.reused_pair_count > 0
    peak = float(np.max(np.abs(f_exact)))
    rms = float(np.sqrt(np.mean((f_reuse - f_exact) ** 2)))
    assert rms < 0.01 * peak


def _plate_in_the_pile(sim):
    sim.step(int(0.4 / sim.dt))
    sim.set_structure_motion(0, velocity=(0.0, 0.0, -0.05))
    sim.step(int(0.6 / sim.dt))           # the plate is in the pile
    assert sim.reused_pair_count > 0


def test_save_and_restore_with_reuse_continue_bit_for_bit():
    _, sim = pile(0.0, contact_reuse=0.05)
    _plate_in_the_pile(sim)
    state = {k: np.copy(v) for k, v in sim.save_state().items()}
    sim.step(300)
    _, again = pile(0.0, contact_reuse=0.05)
    again.restore_state(state)
    again.step(300)
    for a, b in zip(state_arrays(sim), state_arrays(again)):
        assert np.array_equal(a, b)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two numba threads")
def test_reuse_is_thread_count_independent():
    _, one = pile(0.0, contact_reuse=0.05, threads=1)
    _, two = pile(0.0, contact_reuse=0.05, threads=2)
    _plate_in_the_pile(one)
    _plate_in_the_pile(two)
    for a, b in zip(state_arrays(one), state_arrays(two)):
        assert np.array_equal(a, b)
