"""The engine as state plus force terms (dem_core.engine.force_terms, issue 30 part 6): the listed
effects build their terms in one fixed order (whatever order they are listed in), an effect not
listed builds no term and allocates nothing, and each term is timed under its name."""
import numpy as np

from dem_core.engine.force_terms import (BuoyancyTerm, DragTerm, GravityTerm, PairContactTerm,
                                         PlaneContactTerm, ReusedPairContactTerm, Submersion)
from dem_core.engine.simulation import Simulation, SimulationParameters
from dem_core.engine.world import WorldBuilder
from tests.support.bodies import box

WET = ("gravity", "buoyancy", "drag", "damping", "cohesion", "friction", "ridge_contact")


def _world(plane=True):
    wb = WorldBuilder()
    for k, z in enumerate((-0.03, 0.03)):
        wb.add_body(box(0.1, 0.1, 0.05), position=(0.01 * k, 0.0, z), density=900.0,
                    young_modulus=1e5, friction=0.5)
    if plane:
        wb.add_plane(normal=(0, 0, 1), point=(0, 0, -0.06), young_modulus=1e5, friction=0.5)
    return wb.build()


def _names(sim):
    return tuple(term.name for term in sim.force_terms)


def test_terms_come_in_the_engine_order_whatever_the_effects_order():
    sim = Simulation(_world(), effects=WET)
    assert _names(sim) == ("gravity", "submersion", "buoyancy", "drag", "planes", "contacts")
    assert [type(t) for t in sim.force_terms] == [GravityTerm, Submersion, BuoyancyTerm,
                                                  DragTerm, PlaneContactTerm, PairContactTerm]
    assert _names(Simulation(_world(), effects=WET[::-1])) == _names(sim)
    assert _names(Simulation(_world(plane=False), effects=WET)) == (
        "gravity", "submersion", "buoyancy", "drag", "contacts")
    assert _names(Simulation(_world(), effects=("drag",))) == ("submersion", "drag", "planes",
                                                               "contacts")
    reuse = Simulation(_world(), SimulationParameters(contact_reuse=0.05), effects=WET)
    assert isinstance(reuse.force_terms[-1], ReusedPairContactTerm)


def test_an_effect_not_listed_builds_no_term_and_no_arrays():
    sim = Simulation(_world(), effects=("gravity", "friction"))
    assert _names(sim) == ("gravity", "planes", "contacts")
    assert not any(isinstance(t, Submersion) for t in sim.force_terms)
    assert not np.any(sim.sub_volume)        # no submersion: a fresh zero view
    sim.step(20)
    energy = sim.potential_energy()          # its submersion on scratch arrays, not counted
    assert energy["buoyancy"] == 0.0 and energy["gravity"] != 0.0
    assert not any(isinstance(t, Submersion) for t in sim.force_terms)
    assert set(sim.time_shares()) == {"geometry", "broadphase", "gravity", "planes",
                                      "contacts", "gather", "integrate", "guard"}


def test_effects_listed_in_another_order_step_bit_identically():
    runs = []
    for effects in (WET, WET[::-1]):
        sim = Simulation(_world(), effects=effects)
        sim.step(40)
        runs.append(sim.save_state())
    assert runs[0].keys() == runs[1].keys()
    for key in runs[0]:
        assert np.array_equal(runs[0][key], runs[1][key]), key
