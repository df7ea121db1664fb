"""The one registry of effects (SPEC §2 "Effects"): a scene computes only the effects it lists.

Each effect names the scene kinds that may list it and the DEM kernels it enables in
:class:`dem_core.engine.simulation.Simulation` (empty: the DEM does not evaluate it; the engine
builds one force term of :mod:`dem_core.engine.force_terms` per enabled kernel). Scenes (validation
and the generated reference), the DEM engine, the ship system builder, the FMU set and the OSP
file all read this table; nothing else lists effect names. The ship-system components an effect
calls for are the ship layer's (:data:`models.system.EFFECT_COMPONENTS`, keyed by these names).

A DEM kernel runs only when an effect that needs it is listed: a dry scene (no ``buoyancy``,
no ``drag``) never calls the submersion, buoyancy or drag kernels; a scene without
``ridge_contact`` builds no ridge FMU and no DEM of the ship's ridge; a punch scene builds no ship
component.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Effect", "EFFECTS", "DEM_EFFECTS", "check_effects", "dem_kernels"]


@dataclass(frozen=True)
class Effect:
    name: str
    description: str
    kinds: tuple[str, ...]
    #: DEM kernels (dem_core.engine.forces; "bonds.": dem_core.engine.bonds) the effect enables;
    #: "contact_law" terms are switched in the pair and plane kernels' coefficients (damping,
    #: cohesion, friction)
    dem: tuple[str, ...] = ()


_ALL = ("ridge", "punch", "ship")

EFFECTS: dict[str, Effect] = {e.name: e for e in (
    Effect("gravity", "weight of every body, g = scene.gravity", _ALL,
           dem=("gravity_kernel",)),
    Effect("buoyancy", "buoyancy of the submerged part of each rubble piece / the punch (clip "
           "at z = 0)", _ALL, dem=("submersion_kernel", "buoyancy_kernel")),
    Effect("drag", "quadratic water drag on moving bodies, eq. 16", _ALL,
           dem=("submersion_kernel", "drag_kernel")),
    Effect("damping", "normal damping on dV/dt (eq. 8) and tangential dissipation (eq. 13)",
           _ALL, dem=("contact_law.damping",)),
    Effect("cohesion", "cohesion Y_coh * A0 between rubble pieces, eq. 9", _ALL,
           dem=("contact_law.cohesion",)),
    Effect("friction", "Cundall-Strack tangential force with Coulomb cap, eq. 10-12", _ALL,
           dem=("contact_law.friction",)),
    Effect("freeze_bonds", "freeze bonds between touching rubble pieces, formed at the end of "
           "a creation (assumed model, dem_core.engine.bonds; strength freeze_bond_strength)",
           _ALL, dem=("bonds.bond_kernel",)),
    Effect("ridge_contact", "contact between the structure (punch, hull) and the rubble",
           ("punch", "ship"), dem=("pair_contact_kernel.structure",)),
    Effect("level_ice", "the level-ice sheet: the plane the rubble floats up against; for ship "
           "scenes also the level-ice resistance (eq. 19)", _ALL),
    Effect("propeller", "propeller thrust from KT/KQ(J)", ("ship",)),
    Effect("hydrostatics", "hull buoyancy and restoring moments from the precomputed table "
           "(§4.3)", ("ship",)),
    Effect("open_water_resistance", "ITTC-1957 friction line with form factor (or a user "
           "curve)", ("ship",)),
)}

#: Effects the DEM engine evaluates (the others belong to the ship system or the scene set-up).
DEM_EFFECTS: tuple[str, ...] = tuple(name for name, e in EFFECTS.items() if e.dem)

def check_effects(effects, where: str = "effects") -> tuple[str, ...]:
    """The effects as a tuple, or ValueError naming the first unknown one and the valid ones."""
    effects = tuple(effects)
    for effect in effects:
        if effect not in EFFECTS:
            raise ValueError(f"{where}: unknown effect {effect!r}; valid: {', '.join(EFFECTS)}")
    return effects


def dem_kernels(effects) -> frozenset:
    """The DEM kernels and contact-law terms the effects enable: the names the engine builds
    its force terms from (:func:`dem_core.engine.force_terms.build_force_terms`); effects checked."""
    return frozenset(k for e in check_effects(effects) for k in EFFECTS[e].dem)
