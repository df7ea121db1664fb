"""One registry of effects (dem_core.engine.effects, issue 15 §3): every consumer reads it, unknown
names are refused naming the valid ones, kernels and components of effects a scene does not
list are never built or called, and switching an effect off gives its analytic case."""
import math

import numpy as np
import pytest

import dem_core.engine.forces as fk
from ridge_cosim.ship_system import ship_effects
from dem_core.engine.effects import DEM_EFFECTS, EFFECTS
from dem_core.config.scene import SceneError, load_scene
from dem_core.engine.simulation import Simulation, SimulationParameters
from dem_core.engine.world import WorldBuilder
from models.system import (EFFECT_COMPONENTS, SHIP_COMPONENT_EFFECTS, SHIP_EFFECTS,
                           assemble_ship_system)
from tests.support.bodies import box, incline_sim
from tests.support.shipped import PUNCH_SMALL_SCENE, SHIP_SMALL_SCENE

G = 9.81


def _block(position=(0.0, 0.0, -0.5), density=900.0):
    wb = WorldBuilder()
    wb.add_body(box(0.1, 0.1, 0.05), position=position, density=density, young_modulus=1e5,
                friction=0.5)
    return wb.build()


def test_every_consumer_reads_the_one_registry():
    import dem_core.config.scene as scene_module
    import dem_core.engine.simulation as simulation_module
    assert list(scene_module.EFFECTS) == list(EFFECTS)
    assert simulation_module.KNOWN_EFFECTS == tuple(EFFECTS)
    assert simulation_module.DEM_EFFECTS == DEM_EFFECTS
    assert SHIP_EFFECTS == frozenset(SHIP_COMPONENT_EFFECTS)
    # the ship layer's components are keyed by registry effects that apply to ship scenes
    assert all("ship" in EFFECTS[e].kinds for e in EFFECT_COMPONENTS)
    from dem_core.engine import bonds
    for name, effect in EFFECTS.items():   # kernels the registry names exist in the engine
        for kernel in effect.dem:
            if kernel.startswith("bonds."):
                assert hasattr(bonds, kernel.split(".")[1]), (name, kernel)
            elif not kernel.startswith("contact_law."):
                assert hasattr(fk, kernel.split(".")[0]), (name, kernel)


@pytest.mark.parametrize("make", [
    lambda: Simulation(_block(), effects=("gravity", "wind")),
    lambda: assemble_ship_system({"ship", "wind"}),
], ids=["engine", "ship system"])
def test_unknown_effect_is_refused_naming_the_valid_ones(make):
    with pytest.raises(ValueError) as err:
        make()
    assert "wind" in str(err.value)
    assert ("buoyancy" in str(err.value)) or ("hydrostatics" in str(err.value))


def test_scene_with_an_unknown_or_misplaced_effect_is_refused(tmp_path):
    source = open(PUNCH_SMALL_SCENE).read()
    bad = tmp_path / "bad.toml"
    bad.write_text(source.replace('"gravity"', '"gravity", "wind"', 1))
    with pytest.raises(SceneError, match="wind"):
        load_scene(bad)
    misplaced = tmp_path / "misplaced.toml"
    misplaced.write_text(source.replace('"gravity"', '"gravity", "propeller"', 1))
    with pytest.raises(SceneError, match="propeller"):
        load_scene(misplaced)


def _forbid(monkeypatch, *names):
    for name in names:
        def refuse(*args, _name=name, **kwargs):
            raise AssertionError(f"{_name} called in a scene that does not list its effect")
        monkeypatch.setattr(fk, name, refuse)


def test_dry_scene_never_calls_the_water_kernels(monkeypatch):
    _forbid(monkeypatch, "submersion_kernel", "buoyancy_kernel", "drag_kernel")
    sim = Simulation(_block(), effects=("gravity", "damping", "friction"))
    sim.step(50)
    assert np.isfinite(sim.world.position).all()


def test_scene_without_ridge_contact_builds_no_dem_and_no_ridge_fmu(tmp_path, monkeypatch):
    from ridge_cosim.ship_run import run_ship
    source = open(SHIP_SMALL_SCENE).read()
    assert '"ridge_contact",' in source
    path = tmp_path / "open_water.toml"
    path.write_text(source.replace('"ridge_contact",', "", 1))
    scene = load_scene(path)
    assert "ridge" not in ship_effects(scene)

    def no_dem(*args, **kwargs):
        raise AssertionError("a DEM engine was built for a scene without ridge_contact")
    monkeypatch.setattr(Simulation, "__init__", no_dem)
    result = run_ship(scene, None, mode="monolithic", max_time=0.05)
    assert np.isfinite(result.columns["vx"]).all() and len(result.columns["vx"]) > 1
    assert not np.any(result.columns["ridge_fx"])


def test_punch_scene_calls_for_no_ship_component():
    scene = load_scene(PUNCH_SMALL_SCENE)
    assert ship_effects(scene) == set()


def test_no_drag_no_buoyancy_a_submerged_body_falls_at_g():
    world = _block()
    sim = Simulation(world, SimulationParameters(dt=1e-3), effects=("gravity",))
    z0 = world.position[0, 2]
    sim.step(300)
    t = sim.time
    assert world.position[0, 2] == pytest.approx(z0 - 0.5 * G * t * t, rel=1e-12, abs=1e-12)
    assert world.velocity[0, 2] == pytest.approx(-G * t, rel=1e-12)


def test_buoyancy_without_drag_a_submerged_body_falls_at_its_reduced_weight():
    world = _block(density=950.0)
    sim = Simulation(world, SimulationParameters(dt=1e-3), effects=("gravity", "buoyancy"))
    sim.step(200)
    g_eff = G * (1.0 - 1000.0 / 950.0)   # negative: lighter than water, it rises
    assert world.velocity[0, 2] == pytest.approx(-g_eff * sim.time, rel=1e-9)


def test_no_friction_the_block_slides_down_a_gentle_incline_at_g_sin_theta():
    theta = 10.0   # tan 10° = 0.18 < mu = 0.5: with friction it would stick
    sim, down = incline_sim(theta, 0.5, effects=("gravity", "damping"))
    samples = []
    for _ in range(8):
        sim.step(int(0.05 / sim.dt))
        samples.append((sim.time, float(sim.world.velocity[0] @ down)))
    t, v = np.array(samples[2:]).T
    assert np.polyfit(t, v, 1)[0] == pytest.approx(G * math.sin(math.radians(theta)), rel=1e-2)


def test_ship_scene_without_effects_gets_no_resistance_at_all(tmp_path):
    """effects = [] on a ship: only the listed effects act, so no open-water resistance either
    (before: open water was added whenever level_ice was missing). The bare body then coasts:
    x(t) = x0 + vx0 t exactly, every force column zero."""
    from ridge_cosim.ship_run import run_ship
    source = open(SHIP_SMALL_SCENE).read()
    start = source.index("effects = [")
    end = source.index("]", start) + 1
    path = tmp_path / "bare.toml"
    path.write_text(source[:start] + "effects = []" + source[end:])
    scene = load_scene(path)
    assert scene.effects == () or list(scene.effects) == []
    assert ship_effects(scene) == set()
    assert set(assemble_ship_system(set()).components) == {"ship"}
    assert set(assemble_ship_system({"propeller"}, {"n": 5.0}).components) == {"ship", "propeller"}
    result = run_ship(scene, None, mode="monolithic", max_time=0.5)
    c = result.columns
    for column in ("open_water_fx", "level_ice_fx", "propeller_fx", "ridge_fx", "hydrostatics_fz"):
        assert not np.any(c[column]), column
    vx0 = c["vx"][0]
    assert vx0 > 0 and np.all(c["vx"] == vx0)
    np.testing.assert_allclose(c["x"] - c["x"][0], vx0 * (c["time"] - c["time"][0]), atol=1e-12)
