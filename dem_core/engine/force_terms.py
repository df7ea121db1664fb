"""The engine's force terms: one small unit per force an effect switches on (issue 30 part 6).

:func:`build_force_terms` turns the DEM kernels the listed effects enable
(:func:`dem_core.engine.effects.dem_kernels`) into an ordered tuple of terms; an effect that is not
listed builds no term and allocates nothing. Each term holds the arrays it owns and the
parameters it needs, and its ``apply(ev)`` calls its numba kernel of :mod:`dem_core.engine.forces`
with one force evaluation's :class:`Evaluation`. The engine times each term under its ``name``
(:meth:`dem_core.engine.simulation.Simulation.time_shares`).

The order is fixed, whatever order the effects are listed in: gravity, submersion, buoyancy,
drag, planes, pair contacts, freeze bonds. The body loads add into the same arrays in this order, so the
sums are bit-for-bit those of the engine before the terms.

Contact-law effects (damping, cohesion, friction) build no term: they set the coefficients of
the contact law the plane and pair terms share (:func:`contact_setup`).
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from dem_core.engine import forces as fk
from dem_core.engine.bonds import BondTerm
from dem_core.engine.contact_law import ContactLaw

__all__ = ["Evaluation", "GravityTerm", "Submersion", "BuoyancyTerm", "DragTerm",
           "PlaneContactTerm", "PairContactTerm", "ReusedPairContactTerm", "contact_setup",
           "build_force_terms"]

#: One force evaluation's inputs for the terms: world; dynamic (all dynamic bodies), awake,
#: slots (their slots in dynamic), active_pairs (narrow-phased pairs); shapes
#: (:class:`dem_core.engine.engine_state.Shapes`); bodies (:class:`~dem_core.engine.forces.BodyArrays`);
#: spring_dt s (tangential springs, eq. 11), dt s (the step); loads
#: (:class:`dem_core.engine.engine_state.BodyLoads`, ext_force / ext_torque added to);
#: pairs (:class:`dem_core.engine.engine_state.PairList`).
Evaluation = namedtuple("Evaluation", "world dynamic awake slots active_pairs shapes bodies "
                                      "spring_dt dt loads pairs")


class GravityTerm:
    """Weight of every awake body (effect gravity)."""
    name = "gravity"

    def __init__(self, gravity):
        self.gravity = gravity

    def apply(self, ev):
        fk.gravity_kernel(ev.awake, self.gravity, ev.world.inverse_mass, ev.loads.ext_force)


class Submersion:
    """The submerged volume (B,) m^3 and its centroid (B, 3) m of each body below the water
    level (clip at z = water_level), which buoyancy and drag read."""
    name = "submersion"

    def __init__(self, n_bodies: int, water_level: float):
        self.water_level = water_level
        self.volume = np.zeros(n_bodies)
        self.centroid = np.zeros((n_bodies, 3))

    def apply(self, ev):
        self.compute(ev.awake, ev.world, ev.shapes, self.volume, self.centroid)

    def compute(self, bodies, world, shapes, volume, centroid):
        fk.submersion_kernel(bodies, self.water_level, shapes.polyhedra,
                             world.geometry.bounding_radius, world.volume, shapes.scratch[0],
                             world.position, volume, centroid)


class BuoyancyTerm:
    """Buoyancy of each body's submerged part (effect buoyancy)."""
    name = "buoyancy"

    def __init__(self, submersion: Submersion, water_density: float, gravity):
        self.submersion = submersion
        self.water_density = water_density
        self.gravity = gravity

    def apply(self, ev):
        s = self.submersion
        fk.buoyancy_kernel(ev.awake, self.water_density, self.gravity, ev.world.position,
                           s.volume, s.centroid, ev.loads.ext_force, ev.loads.ext_torque)


class DragTerm:
    """Quadratic water drag, eq. 16 (effect drag)."""
    name = "drag"

    def __init__(self, submersion: Submersion, water_density: float, drag_coefficient: float):
        self.submersion = submersion
        self.water_density = water_density
        self.drag_coefficient = drag_coefficient

    def apply(self, ev):
        w = ev.world
        fk.drag_kernel(ev.awake, self.water_density, self.drag_coefficient, w.mean_area,
                       w.volume, self.submersion.volume, w.inertia, ev.bodies, ev.dt,
                       ev.loads.ext_force, ev.loads.ext_torque)


class PlaneContactTerm:
    """Contacts of the dynamic bodies with the world's planes (always on where the world has
    planes): spring (D, P, 3) the tangential springs, body_force (D, P, 3) N each plane's
    force on each body, overlap (B,) m^3 each body's plane overlap volume (the guard reads
    it, zeros without planes); friction (P,) the planes' μ the contact law uses."""
    name = "planes"

    def __init__(self, n_bodies: int, n_dynamic: int, n_planes: int, friction, law):
        self.spring = np.zeros((n_dynamic, n_planes, 3))
        self.body_force = np.zeros((n_dynamic, n_planes, 3))
        self.overlap = np.zeros(n_bodies)
        self.friction = friction
        self.law = law

    def apply(self, ev):
        w = ev.world
        fk.plane_contact_kernel(
            ev.dynamic, ev.slots,
            fk.PlaneArrays(w.plane_normal, w.plane_offset, w.plane_velocity, w.plane_young,
                           self.friction, w.plane_active),
            ev.shapes.polyhedra, w.geometry.bounding_radius, ev.shapes.scratch[0], ev.bodies,
            self.law, ev.spring_dt,
            fk.PlaneContactArrays(self.spring, ev.loads.ext_force, ev.loads.ext_torque,
                                  self.body_force, self.overlap))

    def reactions(self) -> np.ndarray:
        """(P, 3) N: the force the bodies exert on each plane."""
        return -self.body_force.sum(axis=0)


class PairContactTerm:
    """Body-body contacts of the narrow-phased pairs, every touching pair intersected exactly
    (always on; pairs with a structure part only with ridge_contact, see
    :class:`dem_core.engine.engine_state.BroadPhase`)."""
    name = "contacts"

    def __init__(self, law):
        self.law = law

    def apply(self, ev):
        p = ev.pairs
        if p.a.size:
            s = ev.shapes
            fk.pair_contact_kernel(ev.active_pairs, p.a, p.b, s.polyhedra, s.aabb,
                                   fk.OverlapScratch(*s.scratch), ev.bodies, ev.world.is_rubble,
                                   self.law, ev.spring_dt, p.arrays)


class ReusedPairContactTerm(PairContactTerm):
    """Body-body contacts with contact reuse of tolerance epsilon
    (:func:`dem_core.engine.forces.pair_contact_reuse_kernel`; SimulationParameters.contact_reuse)."""

    def __init__(self, law, tolerance: float):
        super().__init__(law)
        self.tolerance = tolerance

    def apply(self, ev):
        p = ev.pairs
        if p.a.size:
            s = ev.shapes
            fk.pair_contact_reuse_kernel(
                ev.active_pairs, p.a, p.b, s.polyhedra, s.aabb, fk.OverlapScratch(*s.scratch),
                ev.bodies, ev.world.is_rubble, self.law, ev.spring_dt, p.arrays,
                fk.ContactReuse(p.reuse_geometry, p.reused, self.tolerance))


def contact_setup(kernels, params, world):
    """(contact law, body friction (B,), plane friction (P,)) with the contact-law effects the
    kernels name: damping (γ_n, γ_t; else 0), cohesion (Y_coh; else 0), friction (the world's
    μ arrays themselves, so set_friction reaches them; else zeros)."""
    damping = "contact_law.damping" in kernels
    law = ContactLaw(*(float(v) for v in (
        params.normal_damping if damping else 0.0, params.tangential_damping if damping else 0.0,
        params.tangential_stiffness_ratio,
        params.cohesion_modulus if "contact_law.cohesion" in kernels else 0.0,
        params.lc_factor, params.lc_fixed)))
    if "contact_law.friction" in kernels:
        return law, world.friction, world.plane_friction
    return law, np.zeros_like(world.friction), np.zeros_like(world.plane_friction)


def build_force_terms(kernels, params, world, gravity, law, planes: PlaneContactTerm,
                      sleep) -> tuple:
    """The terms of the enabled ``kernels`` in the engine's fixed order (module docstring);
    ``planes`` joins them where the world has planes; ``sleep`` (the engine's
    :class:`dem_core.engine.sleep.Sleep`) tells the bonds which bodies are asleep."""
    terms = []
    if "gravity_kernel" in kernels:
        terms.append(GravityTerm(gravity))
    if "submersion_kernel" in kernels:
        submersion = Submersion(world.n_bodies, params.water_level)
        terms.append(submersion)
        if "buoyancy_kernel" in kernels:
            terms.append(BuoyancyTerm(submersion, params.water_density, gravity))
        if "drag_kernel" in kernels:
            terms.append(DragTerm(submersion, params.water_density, params.drag_coefficient))
    if world.plane_normal.shape[0]:
        terms.append(planes)
    if params.contact_reuse > 0.0:
        terms.append(ReusedPairContactTerm(law, float(params.contact_reuse)))
    else:
        terms.append(PairContactTerm(law))
    if "bonds.bond_kernel" in kernels:
        terms.append(BondTerm(params.bond_strength, law, sleep))
    return tuple(terms)
