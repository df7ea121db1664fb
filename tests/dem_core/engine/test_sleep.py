"""Sleeping bodies (dem_core.engine.sleep, issue 14): off is exact, a resting pile sleeps and still
carries its weight, a structure that hits a sleeping pile wakes it and meets the same resistance
as without sleeping, and the sleep state survives a save/restore bit for bit."""
import numpy as np

from tests.support.bodies import G, SIDE, pile, press, state_arrays


def test_sleeping_with_no_sleeper_is_bit_identical_to_sleeping_off():
    _, off = pile(0.0)
    _, never = pile(1e-300)   # the sleep machinery runs, nothing is ever quiet enough
    off.step(1500)
    never.step(1500)
    assert never.sleeping_count == 0
    for a, b in zip(state_arrays(off), state_arrays(never)):
        assert np.array_equal(a, b)


def test_resting_pile_sleeps_and_its_frozen_contacts_still_carry_the_weight():
    world, sim = pile(2e-3)
    sim.step(int(0.4 / sim.dt))
    assert sim.sleeping_count == 8
    assert sim.narrow_phase_pair_count <= np.count_nonzero(world.kinematic[sim.pair_a]
                                                       | world.kinematic[sim.pair_b])
    assert sim.kinetic_energy() == 0.0          # asleep: exactly at rest
    position = world.position.copy()
    sim.step(200)
    assert np.array_equal(world.position, position)
    mass = float(np.sum(1.0 / world.inverse_mass[world.dynamic_bodies]))
    floor = sim.plane_reactions()[0]
    # the floor still holds the pile up: each sleeper's net load is below m v_s / T (the
    # quiet criterion), so the frozen reaction differs from the weight by at most their sum
    imbalance = mass * sim.params.sleep_speed / (sim.params.sleep_steps * sim.dt)
    assert imbalance < 0.1 * mass * G
    assert abs(-floor[2] - mass * G) <= imbalance
    assert abs(floor[0]) <= imbalance and abs(floor[1]) <= imbalance


def test_a_plate_pressing_a_sleeping_pile_wakes_it_and_meets_the_same_resistance():
    world, exact = pile(0.0)
    _, sleepy = pile(2e-3)
    t_exact, f_exact = press(exact)
    t_sleep, f_sleep = press(sleepy)
    np.testing.assert_array_equal(t_exact, t_sleep)
    peak = float(np.max(np.abs(f_exact)))
    assert peak > 0.5 * 8 * 900.0 * SIDE ** 3 * G    # the plate carries the pile's weight
    rms = float(np.sqrt(np.mean((f_sleep - f_exact) ** 2)))
    assert rms < 0.02 * peak                          # no ghost: the pile resists as if awake
    # the plate has gone 2.5 cm down into the 4.3 cm pile: the bottom layer is loaded too
    bottom = np.argsort(world.position[world.dynamic_bodies, 2])[:4]
    assert sleepy.sleeping_count < 8
    assert not sleepy.sleeping[bottom].all()


def test_save_and_restore_with_sleeping_bodies_continue_bit_for_bit():
    _, sim = pile(2e-3)
    sim.step(int(0.4 / sim.dt))
    sim.set_structure_motion(0, velocity=(0.0, 0.0, -0.05))
    sim.step(int(0.45 / sim.dt))       # the plate is ~1 mm above the sleeping pile
    assert sim.sleeping_count == 8 and sim.structure_wrench(0)[0][2] == 0.0
    state = {k: np.copy(v) for k, v in sim.save_state().items()}
    sim.step(400)                      # through the contact: the pile wakes
    assert sim.sleeping_count == 0 and sim.structure_wrench(0)[0][2] > 0.0
    _, again = pile(2e-3)
    again.restore_state(state)
    again.step(400)
    for a, b in zip(state_arrays(sim), state_arrays(again)):
        assert np.array_equal(a, b)
    assert np.array_equal(sim.sleeping, again.sleeping)
