"""Sleeping bodies: simulate only where something happens (issue 14).

Most of a ridge lies at rest far from the structure moving through it. A dynamic body is
*quiet* when neither its speed nor the speed its net load could give it over the sleep window
reaches the sleep speed v_s:

    |v| < v_s,   |omega| r < v_s,   |F| / m * T < v_s,   |tau| / J_min * r * T < v_s,

with r its bounding radius and T = sleep_steps * dt the window. A body that has been quiet for
``sleep_steps`` consecutive steps, and whose every touching contact is with a quiet dynamic body
(no structure), falls asleep: its velocity is set to zero, it is no longer integrated, its body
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
:meth:`dem_core.simulation.Simulation.save_state`.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["awake_lists", "quiet_kernel", "sleep_decision_kernel"]


@nb.njit(cache=True, parallel=True)
def quiet_kernel(bodies, velocity, omega_body, force, torque, inverse_mass, inertia,
                 bounding_radius, sleep_speed, window, quiet):
    """quiet[i] for every i in ``bodies`` (see the module docstring); window T in s."""
    for k in nb.prange(bodies.shape[0]):
        i = bodies[k]
        r = bounding_radius[i]
        v = math.sqrt(velocity[i, 0] ** 2 + velocity[i, 1] ** 2 + velocity[i, 2] ** 2)
        w = math.sqrt(omega_body[i, 0] ** 2 + omega_body[i, 1] ** 2 + omega_body[i, 2] ** 2)
        f = math.sqrt(force[i, 0] ** 2 + force[i, 1] ** 2 + force[i, 2] ** 2)
        t = math.sqrt(torque[i, 0] ** 2 + torque[i, 1] ** 2 + torque[i, 2] ** 2)
        j_min = min(inertia[i, 0], min(inertia[i, 1], inertia[i, 2]))
        quiet[i] = (v < sleep_speed and w * r < sleep_speed
                    and f * inverse_mass[i] * window < sleep_speed
                    and t / j_min * r * window < sleep_speed)


@nb.njit(cache=True, parallel=True)
def sleep_decision_kernel(bodies, quiet, sleeping, quiet_steps, sleep_steps, body_pair_offset,
                          body_pair_index, pair_a, pair_b, pair_volume, kinematic,
                          new_sleeping):
    """new_sleeping[i] for every dynamic body i in ``bodies``; updates quiet_steps[i].

    A body is *calm* when it is quiet and every touching contact (pair_volume > 0) is with a
    quiet dynamic body. A sleeping body stays asleep while calm; an awake one falls asleep once
    calm with ``sleep_steps`` consecutive quiet steps. Reads only ``quiet`` and the pair arrays,
    so the result does not depend on the order in which bodies are visited."""
    for k in nb.prange(bodies.shape[0]):
        i = bodies[k]
        if quiet[i]:
            quiet_steps[i] += 1
        else:
            quiet_steps[i] = 0
        calm = quiet[i]
        if calm:
            for e in range(body_pair_offset[i], body_pair_offset[i + 1]):
                p = body_pair_index[e]
                if pair_volume[p] <= 0.0:
                    continue
                j = pair_b[p] if pair_a[p] == i else pair_a[p]
                if kinematic[j] or not quiet[j]:
                    calm = False
                    break
        if sleeping[i]:
            new_sleeping[i] = calm
        else:
            new_sleeping[i] = calm and quiet_steps[i] >= sleep_steps


def awake_lists(dynamic: np.ndarray, sleeping: np.ndarray, pair_a: np.ndarray,
                pair_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(awake dynamic body ids, their slots in ``dynamic``, pairs with an awake member), all
    int64 in increasing order; kinematic bodies are never asleep."""
    slots = np.flatnonzero(~sleeping[dynamic]).astype(np.int64)
    awake = np.ascontiguousarray(dynamic[slots])
    active = np.flatnonzero(~(sleeping[pair_a] & sleeping[pair_b])).astype(np.int64)
    return awake, slots, active
