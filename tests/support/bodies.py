"""Small engine scenes the tests share (no test module imports another): box vertices, a block
on an incline, two stacked blocks on a floor, a pile of ice cubes under a kinematic plate, its
state arrays, and the plate pressing it."""
import math

import numpy as np

from dem_core.engine.simulation import Simulation, SimulationParameters
from dem_core.engine.world import WorldBuilder

G = 9.81
SIDE = 0.02       # cube edge, m
GAP = 0.001       # initial gap between cubes, m
YOUNG = 9.09e4    # Table 8 ice, Pa


def cube(a):
    return np.array([[x, y, z] for x in (-a / 2, a / 2) for y in (-a / 2, a / 2)
                     for z in (-a / 2, a / 2)])


def pile(sleep_speed, *, with_plate=True, contact_reuse=0.0, threads=None):
    """2 x 2 x 2 ice cubes dropped onto a floor (dry, strongly damped), and a steel-free
    kinematic plate 2 cm above the pile's top, at rest; ``contact_reuse`` and ``threads`` are
    the engine's (SimulationParameters)."""
    wb = WorldBuilder()
    for k in range(2):
        for j in range(2):
            for i in range(2):
                wb.add_body(cube(SIDE), position=((i - 0.5) * (SIDE + GAP), (j - 0.5) * (SIDE + GAP),
                                                  SIDE / 2 + GAP + k * (SIDE + GAP)),
                            density=900.0, young_modulus=YOUNG, friction=0.5)
    wb.add_plane(normal=(0, 0, 1), point=(0, 0, 0), young_modulus=YOUNG, friction=0.5)
    if with_plate:
        top = 2 * SIDE + 3 * GAP
        wb.add_structure([np.array([[x, y, z] for x in (-0.03, 0.03) for y in (-0.03, 0.03)
                                    for z in (0.0, 0.01)])],
                         position=(0.0, 0.0, top + 0.02), young_modulus=YOUNG, friction=0.5)
    world = wb.build()
    params = SimulationParameters(normal_damping=2.0, tangential_damping=1.0,
                                  sleep_speed=sleep_speed, contact_reuse=contact_reuse,
                                  threads=threads)
    return world, Simulation(world, params, effects=("gravity", "damping", "friction",
                                                     "ridge_contact"))


def state_arrays(sim):
    w = sim.world
    return [w.position, w.quaternion, w.velocity, w.omega_body, sim.force, sim.torque,
            sim.pair_spring]


def press(sim, depth_rate=0.05, duration=0.5):
    """Drive the plate down at depth_rate m/s for ``duration`` s after the pile has rested;
    returns (times, plate force z) sampled every 20 steps."""
    sim.step(int(0.4 / sim.dt))
    sim.set_structure_motion(0, velocity=(0.0, 0.0, -depth_rate))
    times, forces = [], []
    for _ in range(int(duration / sim.dt) // 20):
        sim.step(20)
        times.append(sim.time)
        forces.append(sim.structure_wrench(0)[0][2])
    return np.array(times), np.array(forces)


def box(a, b, c):
    """Vertices of an a x b x c box centred at the origin (m)."""
    return np.array([[x, y, z] for x in (-a / 2, a / 2) for y in (-b / 2, b / 2)
                     for z in (-c / 2, c / 2)])


def incline_sim(theta_deg, mu, effects=("gravity", "damping", "friction")):
    """A 10 x 10 x 2 cm ice block resting on a plane inclined by theta_deg (μ for both);
    returns (sim, unit vector down the slope)."""
    theta = math.radians(theta_deg)
    normal = np.array([-math.sin(theta), 0.0, math.cos(theta)])
    size = (0.1, 0.1, 0.02)
    wb = WorldBuilder()
    q = (math.cos(-theta / 2), 0.0, math.sin(-theta / 2), 0.0)  # body z -> plane normal
    wb.add_body(box(*size), position=tuple(normal * size[2] / 2), orientation=q, density=900.0,
                young_modulus=1e5, friction=mu)
    wb.add_plane(normal=normal, point=(0, 0, 0), young_modulus=1e5, friction=mu)
    sim = Simulation(wb.build(), SimulationParameters(normal_damping=2.0, tangential_damping=0.2),
                     effects=effects)
    return sim, np.array([-math.cos(theta), 0.0, -math.sin(theta)])


def two_block_scene():
    """A 10 x 10 x 2 cm block sliding and spinning on a floor with a 5 x 5 x 2 cm block on it."""
    wb = WorldBuilder()
    wb.add_body(box(0.1, 0.1, 0.02), position=(0, 0, 0.0099), density=900.0, young_modulus=1e5,
                friction=0.5, velocity=(0.05, 0.0, 0.0), angular_velocity=(0.0, 0.0, 1.0))
    wb.add_body(box(0.05, 0.05, 0.02), position=(0.01, 0.0, 0.0297), density=900.0,
                young_modulus=1e5, friction=0.5)
    wb.add_plane(normal=(0, 0, 1), point=(0, 0, 0), young_modulus=1e5, friction=0.5)
    return wb.build()
