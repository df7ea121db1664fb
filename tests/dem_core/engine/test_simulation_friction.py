"""Simulation.set_friction: changes μ of bodies and planes from the next step on, is validated,
and never switches friction on in a run whose effects leave it off."""
import math

import numpy as np
import pytest

from tests.support.bodies import incline_sim

G = 9.81
THETA = math.radians(35.0)          # tan 35° = 0.70: slides at μ = 0.5, sticks at μ = 1


def _block_on_incline(effects):
    return incline_sim(math.degrees(THETA), 0.5, effects)


def _downhill_acceleration(sim, down, duration=0.2):
    v0, t0 = float(sim.world.velocity[0] @ down), sim.time
    sim.step(int(duration / sim.dt))
    return (float(sim.world.velocity[0] @ down) - v0) / (sim.time - t0)


def test_set_friction_changes_sliding_from_the_next_step():
    sim, down = _block_on_incline(("gravity", "damping", "friction"))
    sim.step(int(0.1 / sim.dt))                                     # settle and start sliding
    coulomb = G * (math.sin(THETA) - 0.5 * math.cos(THETA))
    assert _downhill_acceleration(sim, down) == pytest.approx(coulomb, rel=5e-3)
    sim.set_friction(body_friction=1.0, plane_friction=np.array([1.0]))
    np.testing.assert_array_equal(sim.world.friction, [1.0])
    np.testing.assert_array_equal(sim.world.plane_friction, [1.0])
    _downhill_acceleration(sim, down, 0.3)                          # decelerates to rest
    assert abs(float(sim.world.velocity[0] @ down)) < 1e-3
    sim.set_friction(plane_friction=0.0)                # a pair uses the smaller μ: now none
    assert sim.world.friction[0] == 1.0
    sim.step(int(0.05 / sim.dt))
    assert _downhill_acceleration(sim, down) == pytest.approx(G * math.sin(THETA), rel=1e-9)


def test_set_friction_does_not_enable_friction_when_the_effect_is_off():
    sim, down = _block_on_incline(("gravity", "damping"))
    sim.set_friction(body_friction=1.0, plane_friction=1.0)
    assert sim.world.friction[0] == 1.0 and sim.world.plane_friction[0] == 1.0
    sim.step(int(0.05 / sim.dt))
    assert _downhill_acceleration(sim, down) == pytest.approx(G * math.sin(THETA), rel=1e-9)


@pytest.mark.parametrize("kwargs, words", [
    (dict(body_friction=-0.1), "body_friction"),
    (dict(plane_friction=float("nan")), "plane_friction"),
    (dict(body_friction=[0.5, 0.5]), "shape"),
    (dict(plane_friction="rough"), "plane_friction"),
    (dict(body_friction=True), "body_friction"),
])
def test_set_friction_refuses_bad_values_and_changes_nothing(kwargs, words):
    sim, _ = _block_on_incline(("gravity", "friction"))
    with pytest.raises(ValueError, match=words):
        sim.set_friction(plane_friction=0.2, **kwargs) if "body_friction" in kwargs \
            else sim.set_friction(body_friction=0.2, **kwargs)
    assert sim.world.friction[0] == 0.5 and sim.world.plane_friction[0] == 0.5



def test_re_evaluating_an_unchanged_state_does_not_advance_the_tangential_springs():
    # eq. 11: the spring integrates the sliding velocity over time, once per step. Forces
    # re-evaluated at the same positions (set_plane, set_structure_motion, refresh) must leave
    # it alone while the contact sticks (sliding, the Coulomb cap rewrites it from the current
    # velocity); before, every re-evaluation added another k_t u_t dt.
    sim, down = incline_sim(20.0, 0.5)                  # tan 20° < μ = 0.5: static friction
    sim.step(int(0.05 / sim.dt))                        # landed: sticking, still creeping
    creeping = 0
    for k in range(40):
        sim.step(5)
        spring = sim._plane_spring.copy()
        creeping += float(np.linalg.norm(sim.world.velocity[0])) > 1e-6
        if k % 2:
            sim.refresh()
        else:
            sim.set_plane(0, velocity=(0.0, 0.0, 0.0))
        sim.step(0)                                     # forces at the same state
        np.testing.assert_allclose(sim._plane_spring, spring, rtol=1e-12, atol=0)  # round-off
    assert creeping > 10
