"""Sleeping bodies: simulate only where something happens (issue 14).

Most of a ridge lies at rest far from the structure moving through it. A dynamic body is
*quiet* when neither its speed nor the speed its net load could give it over the sleep window
reaches the sleep speed v_s:

    |v| < v_s,   |omega| r < v_s,   |F| / m * T < v_s,   |tau| / J_min * r * T < v_s,

with r its bounding radius and T = sleep_steps * dt the window. A body that has been quiet for
``sleep_steps`` consecutive steps, and whose every touching contact and intact freeze bond is
with a quiet dynamic body (no structure), falls asleep: its velocity is set to zero, it is no longer integrated, its body
loads (gravity, buoyancy, drag, static planes) are frozen at their last values, and contacts
between two sleeping bodies are not narrow-phased (their last forces are kept and still summed,
so a sleeping body's net load stays known at no cost). Contacts with an awake body are evaluated
every step; a sleeping body whose net load (frozen plus fresh contacts) stops being quiet, that
touches a structure, or that touches a body that is not quiet, wakes before the step's
integration, with the step's complete forces (its frozen ones are exact for the pose it has
kept). Moving planes (ridge creation) keep everything awake.

The sleep speed v_s (m/s) is the accuracy knob: 0 turns sleeping off, and the engine is then
bit-identical to one without this module. Decisions are per body from arrays of the step's end
state, so they do not depend on the thread count; the sleep state is part of
:meth:`dem_core.engine.simulation.Simulation.save_state`.
"""
from __future__ import annotations

import math
from collections import namedtuple

import numba as nb
import numpy as np

__all__ = ["Sleep", "SleepCriterion", "SleepState", "any_plane_moving", "awake_lists",
           "sleep_step_kernel"]

#: The quiet test's parameters: speed v_s m/s, window T = steps * dt s, steps (int) the quiet
#: steps before a body sleeps.
SleepCriterion = namedtuple("SleepCriterion", "speed window steps")
#: Per-body sleep state, (B,) each: quiet, blocked bool scratch; sleeping bool; quiet_steps
#: int count; frozen_ext_force, frozen_ext_torque (B, 3) N, N m, the body loads kept asleep.
SleepState = namedtuple("SleepState", "quiet blocked sleeping quiet_steps frozen_ext_force "
                                      "frozen_ext_torque")


@nb.njit(cache=True)
def any_plane_moving(plane_active, plane_velocity):
    """Whether an active plane has a non-zero velocity (then nothing sleeps). A kernel, not
    numpy: the two reductions and their temporaries cost tens of microseconds per step."""
    for q in range(plane_active.shape[0]):
        if plane_active[q] and (plane_velocity[q, 0] != 0.0 or plane_velocity[q, 1] != 0.0
                                or plane_velocity[q, 2] != 0.0):
            return True
    return False


@nb.njit(cache=True, inline="always")
def _is_quiet(i, velocity, omega_body, force, torque, inverse_mass, inertia, bounding_radius,
              sleep_speed, window):
    """Body i is quiet (see the module docstring); window T in s."""
    r = bounding_radius[i]
    v = math.sqrt(velocity[i, 0] ** 2 + velocity[i, 1] ** 2 + velocity[i, 2] ** 2)
    w = math.sqrt(omega_body[i, 0] ** 2 + omega_body[i, 1] ** 2 + omega_body[i, 2] ** 2)
    f = math.sqrt(force[i, 0] ** 2 + force[i, 1] ** 2 + force[i, 2] ** 2)
    t = math.sqrt(torque[i, 0] ** 2 + torque[i, 1] ** 2 + torque[i, 2] ** 2)
    j_min = min(inertia[i, 0], min(inertia[i, 1], inertia[i, 2]))
    return (v < sleep_speed and w * r < sleep_speed
            and f * inverse_mass[i] * window < sleep_speed
            and t / j_min * r * window < sleep_speed)


@nb.njit(cache=True)
def sleep_step_kernel(bodies, state, inertia, bounding_radius, net_load, body_load, contacts,
                      links, kinematic, criterion, sleep):
    """One step's sleep and wake decisions for the dynamic ``bodies``, applied; returns how
    many bodies changed state. state: :class:`~dem_core.engine.forces.BodyArrays` (velocity and
    omega_body read and written, inverse_mass read); net_load (force, torque) (B, 3) the
    step's net loads; body_load (ext_force, ext_torque) (B, 3) the body loads; contacts
    (pair_a, pair_b, pair_volume) the pair list; links (body_a, body_b, intact) the freeze
    bonds (dem_core.engine.bonds), which count as touching while intact, touching or not;
    kinematic (B,) bool; criterion
    (:class:`SleepCriterion`); sleep (:class:`SleepState`, updated).

    A body is *calm* when it is quiet and every touching contact (pair_volume > 0) is with a
    quiet dynamic body. A sleeping body stays asleep while calm; an awake one falls asleep once
    calm with ``sleep_steps`` consecutive quiet steps (quiet_steps counts them). A body that
    falls asleep stops (velocity and angular velocity zero) and freezes its body loads
    (ext_force/ext_torque, N and N m, into frozen_ext_force/frozen_ext_torque); one that wakes
    drops them and restarts its count. quiet and blocked (B,) bool are scratch.

    Serial, in three passes (quiet bodies; pairs that block a body: touching a structure or a
    body that is not quiet; the decisions), each from the step's end state only, so the result
    does not depend on the visiting order or the thread count. One serial kernel instead of two
    parallel ones plus numpy: about 0.1 ms per step on ship_ridge (1 235 bodies, 8 300 pairs,
    measured), and no parallel region to start on shared cores."""
    velocity = state.velocity
    omega_body = state.omega_body
    inverse_mass = state.inverse_mass
    force, torque = net_load
    ext_force, ext_torque = body_load
    pair_a, pair_b, pair_volume = contacts
    sleep_speed, window, sleep_steps = criterion
    quiet, blocked, sleeping, quiet_steps, frozen_ext_force, frozen_ext_torque = sleep
    for k in range(bodies.shape[0]):
        i = bodies[k]
        quiet[i] = _is_quiet(i, velocity, omega_body, force, torque, inverse_mass, inertia,
                             bounding_radius, sleep_speed, window)
        blocked[i] = False
    for p in range(pair_a.shape[0]):
        if pair_volume[p] <= 0.0:
            continue
        a = pair_a[p]
        b = pair_b[p]
        if kinematic[b] or not quiet[b]:
            blocked[a] = True
        if kinematic[a] or not quiet[a]:
            blocked[b] = True
    link_a, link_b, intact = links
    for k in range(link_a.shape[0]):
        if intact[k]:
            if not quiet[link_b[k]]:
                blocked[link_a[k]] = True
            if not quiet[link_a[k]]:
                blocked[link_b[k]] = True
    changed = 0
    for k in range(bodies.shape[0]):
        i = bodies[k]
        if quiet[i]:
            quiet_steps[i] += 1
        else:
            quiet_steps[i] = 0
        calm = quiet[i] and not blocked[i]
        asleep = calm if sleeping[i] else calm and quiet_steps[i] >= sleep_steps
        if asleep == sleeping[i]:
            continue
        changed += 1
        sleeping[i] = asleep
        for c in range(3):
            if asleep:
                velocity[i, c] = 0.0
                omega_body[i, c] = 0.0
                frozen_ext_force[i, c] = ext_force[i, c]
                frozen_ext_torque[i, c] = ext_torque[i, c]
            else:
                frozen_ext_force[i, c] = 0.0
                frozen_ext_torque[i, c] = 0.0
        if not asleep:
            quiet_steps[i] = 0
    return changed


def awake_lists(dynamic: np.ndarray, sleeping: np.ndarray, pair_a: np.ndarray,
                pair_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(awake dynamic body ids, their slots in ``dynamic``, pairs with an awake member), all
    int64 in increasing order; kinematic bodies are never asleep."""
    slots = np.flatnonzero(~sleeping[dynamic]).astype(np.int64)
    awake = np.ascontiguousarray(dynamic[slots])
    active = np.flatnonzero(~(sleeping[pair_a] & sleeping[pair_b])).astype(np.int64)
    return awake, slots, active


_NO_LINKS = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.bool_))


class Sleep:
    """The engine's sleep unit: the sleep state of the B bodies (:attr:`state`, a
    :class:`SleepState`) and, with sleep speed v_s > 0 (m/s, ``on``), the per-step decision
    over a window of ``steps`` steps."""

    FIELDS = ("sleeping", "quiet_steps", "frozen_ext_force", "frozen_ext_torque")

    def __init__(self, n_bodies: int, speed: float, steps):
        self.speed = float(speed)
        self.steps = steps
        self.state = SleepState(*(np.zeros(n_bodies, dtype=np.bool_) for _ in range(3)),
                                np.zeros(n_bodies, dtype=np.int64), np.zeros((n_bodies, 3)),
                                np.zeros((n_bodies, 3)))

    @property
    def on(self) -> bool:
        return self.speed > 0.0

    def decide(self, world, dynamic, body_arrays, loads, pairs, dt: float, bonds=None) -> bool:
        """The step's sleep and wake decisions at its forces (before the closing kick);
        ``loads`` (dem_core.engine.engine_state.BodyLoads), ``pairs`` (PairList), ``bonds`` the
        freeze bonds (:class:`dem_core.engine.bonds.BondArrays` or None). A moving plane
        wakes everything. Returns whether a body changed state (the awake lists are stale)."""
        if any_plane_moving(world.plane_active, world.plane_velocity):
            woke = self.wake_all()
            self.state.quiet_steps[dynamic] = 0
            return woke
        return bool(sleep_step_kernel(
            dynamic, body_arrays, world.inertia, world.geometry.bounding_radius,
            (loads.force, loads.torque), (loads.ext_force, loads.ext_torque),
            (pairs.a, pairs.b, pairs.arrays.volume),
            _NO_LINKS if bonds is None else (bonds.body_a, bonds.body_b, bonds.intact),
            world.kinematic,
            SleepCriterion(self.speed, self.steps * dt, int(self.steps)), self.state))

    def wake_all(self) -> bool:
        """Wake every sleeping body; returns whether one was asleep."""
        s = self.state
        if not s.sleeping.any():
            return False
        s.sleeping[...] = False
        s.frozen_ext_force.fill(0.0)
        s.frozen_ext_torque.fill(0.0)
        s.quiet_steps.fill(0)
        return True

    def saved(self) -> dict:
        """Copies of the state a continuation needs (empty when off)."""
        return {name: getattr(self.state, name).copy() for name in self.FIELDS} if self.on \
            else {}

    def restore(self, state: dict) -> bool:
        """Everything awake, then the saved state where there is one (and sleeping is on);
        returns whether it was restored."""
        s = self.state
        s.sleeping[...] = False
        s.frozen_ext_force.fill(0.0)
        s.frozen_ext_torque.fill(0.0)
        s.quiet_steps.fill(0)
        if not (self.on and "sleeping" in state):
            return False
        for name in self.FIELDS:
            getattr(s, name)[...] = state[name]
        return True
