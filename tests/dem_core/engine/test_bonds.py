"""Freeze bonds (dem_core.engine.bonds) against closed-form mechanics: a bonded pair is a spring
k = Y A / Lc between its anchors (period 2 pi sqrt(m_red / k), energy conserved without
damping), it breaks at sigma_b A (the kinetic energy left is the start's minus the spring's
at the break), bonds form at touching rubble pairs without changing the forces, and a run
with bonds continues bit for bit from a saved state."""
import math

import numpy as np
import pytest

from dem_core.engine.contact_law import characteristic_length
from dem_core.engine.simulation import Simulation, SimulationParameters
from dem_core.engine.world import WorldBuilder
from tests.support.bodies import YOUNG, cube, pile

SIDE, GAP, AREA, DENSITY = 0.02, 0.004, 1e-4, 900.0


def _bonded_pair(speed, strength, damping=0.0, spin=0.0):
    """Two cubes GAP apart along x, bonded at the midpoint (area AREA), moving apart at
    +-speed/2 and turning about x at +-spin/2 rad/s; no gravity, no contact (they never
    touch)."""
    wb = WorldBuilder()
    for sign in (-1, 1):
        wb.add_body(cube(SIDE), position=(sign * (SIDE + GAP) / 2, 0.0, 0.0), density=DENSITY,
                    young_modulus=YOUNG, friction=0.5, is_rubble=True,
                    velocity=(sign * speed / 2, 0.0, 0.0),
                    angular_velocity=(sign * spin / 2, 0.0, 0.0))
    world = wb.build()
    sim = Simulation(world, SimulationParameters(bond_strength=strength, normal_damping=damping),
                     effects=("freeze_bonds",) + (("damping",) if damping else ()))
    sim.set_bonds([0], [1], [[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]], [AREA])
    mass = DENSITY * SIDE ** 3
    radius = (3 * SIDE ** 3 / (4 * math.pi)) ** (1 / 3)
    k = YOUNG * AREA / characteristic_length(radius, radius)
    return sim, mass, k


def _energy(sim, mass, k):
    w = sim.world
    stretch = w.position[1, 0] - w.position[0, 0] - (SIDE + GAP)
    return 0.5 * mass * float(np.sum(w.velocity ** 2)) + 0.5 * k * stretch ** 2


def test_bonded_pair_is_a_spring_with_the_contact_stiffness():
    sim, mass, k = _bonded_pair(speed=1e-3, strength=1e9)
    m_red = mass / 2
    period = 2 * math.pi * math.sqrt(m_red / k)
    e0 = _energy(sim, mass, k)
    crossings, energies, last = [], [], None
    while sim.time < 3.2 * period:
        sim.step(1)
        rel = sim.world.velocity[1, 0] - sim.world.velocity[0, 0]
        if last is not None and last > 0 >= rel:      # the stretch at its maximum
            crossings.append(sim.time)
        last = rel
        energies.append(_energy(sim, mass, k))
    measured = np.diff(crossings).mean()
    assert len(crossings) == 3
    assert measured == pytest.approx(period, rel=2e-3)
    # the leapfrog's energy error is O(dt^2) and does not drift
    assert max(abs(e - e0) for e in energies) < 1e-3 * e0
    assert sim.bond_counts == (1, 0)


def test_bond_twists_back_at_the_springs_frequency():
    """Twisted about the line through both centroids and the anchor, the pair is a torsion
    spring k_r = k A / (4 pi) (a circular patch's Y I / Lc; the anchors stay put): its period
    is 2 pi sqrt(i_red / k_r), i_red = I / 2 with I = m a^2 / 6 the cube's."""
    sim, mass, k = _bonded_pair(speed=0.0, strength=1e9, spin=1e-2)
    period = 2 * math.pi * math.sqrt(mass * SIDE ** 2 / 12 / (k * AREA / (4 * math.pi)))
    turns, last = [], None
    while sim.time < 3.2 * period:
        sim.step(1)
        rel = sim.world.omega_world()[1, 0] - sim.world.omega_world()[0, 0]
        if last is not None and last > 0 >= rel:
            turns.append(sim.time)
        last = rel
    assert len(turns) == 3
    # each turning point is found to within a step: the mean of two periods to one
    assert np.diff(turns).mean() == pytest.approx(period, abs=sim.dt)
    assert np.allclose(sim.world.position[:, 1:], 0.0, atol=1e-12)


@pytest.mark.parametrize("factor, breaks", [(0.98, False), (1.02, True)])
def test_bond_breaks_at_its_strength(factor, breaks):
    # the pair reaches the stretch d = v_rel sqrt(m_red / k): spring force v_rel sqrt(m_red k)
    strength = 1.0
    sim, mass, k = _bonded_pair(speed=1.0, strength=strength)
    speed = factor * strength * AREA / math.sqrt(mass / 2 * k)
    sim, mass, k = _bonded_pair(speed=speed, strength=strength)
    e0 = _energy(sim, mass, k)
    sim.step(int(2 * math.pi * math.sqrt(mass / 2 / k) / sim.dt))
    assert sim.bond_counts == ((0, 1) if breaks else (1, 0))
    if breaks:
        # free flight after the break: the kinetic energy is the start's less the spring's
        # energy at the breaking stretch sigma_b A / k (to the step's resolution)
        kinetic = 0.5 * mass * float(np.sum(sim.world.velocity ** 2))
        assert kinetic == pytest.approx(e0 - 0.5 * (strength * AREA) ** 2 / k, rel=0.02)
        assert sim.world.velocity[1, 0] > 0 > sim.world.velocity[0, 0]


def test_damped_bond_loses_energy():
    sim, mass, k = _bonded_pair(speed=1e-3, strength=1e9, damping=0.2)
    e0 = _energy(sim, mass, k)
    sim.step(int(1.0 * 2 * math.pi * math.sqrt(mass / 2 / k) / sim.dt))
    # damping ratio 0.2: after one period the amplitude is exp(-2 pi 0.2 / sqrt(1 - 0.04))
    ratio = _energy(sim, mass, k) / e0
    assert ratio == pytest.approx(math.exp(-2 * 2 * math.pi * 0.2 / math.sqrt(1 - 0.04)),
                                  rel=0.1)


def test_bonds_form_at_touching_rubble_and_pull_nothing_then():
    world, sim = pile(0.0, with_plate=False)
    del sim
    world.is_rubble[:] = True
    sim = Simulation(world, SimulationParameters(normal_damping=2.0, tangential_damping=1.0,
                                                 bond_strength=1e4),
                     effects=("gravity", "damping", "friction", "freeze_bonds"))
    sim.step(int(0.4 / sim.dt))
    force = sim.force.copy()
    touching = int(np.count_nonzero(sim.pair_volume > 0))
    assert touching >= 4           # at rest, each upper cube on the one below it
    assert sim.form_bonds() == touching
    _, _, point_a, point_b, area, rotation = sim.bond_points()
    assert np.allclose(point_a, point_b, rtol=0, atol=1e-15) and np.all(area > 0)
    weight = 900.0 * SIDE ** 3 * 9.81
    sim.step(1)
    # one step on, the bonds' forces are of the step's motion only (the pile at rest)
    assert np.max(np.abs(sim.force - force)) < 1e-6 * weight


def test_run_with_bonds_continues_bit_for_bit():
    sim, mass, k = _bonded_pair(speed=2e-3, strength=1e9, damping=0.2)
    sim.step(50)
    saved = sim.save_state()
    sim.step(80)
    reference = sim.world.position.copy(), sim.world.velocity.copy()
    again, _, _ = _bonded_pair(speed=0.0, strength=1e9, damping=0.2)
    again.restore_state(saved)
    again.step(80)
    assert np.array_equal(again.world.position, reference[0])
    assert np.array_equal(again.world.velocity, reference[1])


def test_bonds_need_their_effect_and_valid_bodies():
    sim, _, _ = _bonded_pair(speed=0.0, strength=1.0)
    with pytest.raises(ValueError, match="two different bodies"):
        sim.set_bonds([0], [0], [[0, 0, 0]], [[0, 0, 0]], [AREA])
    with pytest.raises(ValueError, match="area"):
        sim.set_bonds([0], [1], [[0, 0, 0]], [[0, 0, 0]], [0.0])
    with pytest.raises(ValueError, match="index"):
        sim.set_bonds([0], [2], [[0, 0, 0]], [[0, 0, 0]], [AREA])
    world, plain = pile(0.0, with_plate=False)
    with pytest.raises(ValueError, match="freeze_bonds"):
        plain.form_bonds()


def test_bonds_round_trip_through_a_ridge_file(tmp_path):
    """A ridge file keeps the intact bonds as world quantities (anchors, relative rotation):
    a world rebuilt from the file (its bodies' frames chosen anew) with the file's bonds
    continues the stretched, twisted pair as the original does, to round-off."""
    from dem_core.io.ridgefile import load_ridge, save_ridge
    from dem_core.ridge.builder import ridge_arrays
    sim, _, _ = _bonded_pair(speed=2e-3, strength=1e9, spin=5e-2)
    sim.step(37)
    path = save_ridge(tmp_path / "bonded.npz", ridge_arrays(sim.world, sim),
                      {"scene": "bonded_pair", "seed": 0})
    ridge = load_ridge(path)
    a = ridge.arrays
    body_a, body_b, point_a, point_b, area, rotation = sim.bond_points()
    assert np.array_equal(a["bond_body"], [[0, 1]]) and np.array_equal(a["bond_area"], area)
    assert np.linalg.norm(point_b - point_a) > 1e-6        # stretched when written
    wb = WorldBuilder()
    for i in range(ridge.n_bodies):
        wb.add_body(ridge.body_vertices(i), position=a["position"][i],
                    orientation=a["quaternion"][i], density=float(a["density"][i]),
                    young_modulus=float(a["young_modulus"][i]), friction=0.5, is_rubble=True,
                    velocity=a["velocity"][i], angular_velocity=a["angular_velocity"][i])
    again = Simulation(wb.build(), SimulationParameters(bond_strength=1e9),
                       effects=("freeze_bonds",))
    again.set_bonds(a["bond_body"][:, 0], a["bond_body"][:, 1], a["bond_point"][:, 0],
                    a["bond_point"][:, 1], a["bond_area"], a["bond_rotation"])
    assert again.dt == sim.dt
    sim.step(200)
    again.step(200)
    np.testing.assert_allclose(again.world.position, sim.world.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(again.world.omega_world(), sim.world.omega_world(), rtol=1e-9,
                               atol=1e-12)


def test_a_file_with_bonds_run_without_the_effect_warns(tmp_path):
    from dem_core.config.assembly import FreezeBondWarning, attach_bonds
    from dem_core.io.ridgefile import load_ridge, save_ridge
    from dem_core.ridge.builder import ridge_arrays

    class _Scene:      # the two things attach_bonds asks a scene
        class scene:
            @staticmethod
            def has(effect):
                return False
    sim, _, _ = _bonded_pair(speed=0.0, strength=1.0)
    ridge = load_ridge(save_ridge(tmp_path / "b.npz", ridge_arrays(sim.world, sim),
                                  {"scene": "bonded_pair", "seed": 0}))
    with pytest.warns(FreezeBondWarning, match="1 freeze bonds"):
        assert attach_bonds(sim, _Scene, ridge) == 0


def test_a_bonded_neighbour_wakes_a_sleeping_piece():
    """Sleeping (dem_core.engine.sleep) counts an intact bond as a contact: a chain of three
    bonded cubes, asleep and apart (no contact between them), follows when a plate pushes its
    first cube; the bonds hold (strength far above the push)."""
    wb = WorldBuilder()
    for i in range(3):
        wb.add_body(cube(SIDE), position=(i * (SIDE + GAP), 0.0, 0.0), density=DENSITY,
                    young_modulus=YOUNG, friction=0.5, is_rubble=True)
    wb.add_structure([cube(SIDE)], position=(-(SIDE + GAP / 2), 0.0, 0.0), young_modulus=YOUNG,
                     friction=0.5)
    sim = Simulation(wb.build(), SimulationParameters(bond_strength=1e9, normal_damping=0.2,
                                                      sleep_speed=1e-4, sleep_steps=20),
                     effects=("freeze_bonds", "damping", "ridge_contact"))
    mid = [[(i + 0.5) * (SIDE + GAP), 0.0, 0.0] for i in range(2)]
    sim.set_bonds([0, 1], [1, 2], mid, mid, [AREA, AREA])
    sim.step(40)
    assert sim.sleeping_count == 3
    start = sim.world.position.copy()
    sim.set_structure_motion(0, velocity=(0.02, 0.0, 0.0))
    sim.step(int(0.2 / sim.dt))
    moved = sim.world.position[:3, 0] - start[:3, 0]
    assert np.all(moved > 1e-3), moved          # the plate travelled 4 mm, 2 mm past contact
    assert sim.bond_counts == (2, 0)
