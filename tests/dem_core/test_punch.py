"""Punch test (§4.2, eq. 45) through a small stacked-plate keel: open water against the analytic
weight minus buoyancy, zero net force before contact, a resisting force through the keel."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dem_core.punch import (CSV_COLUMNS, open_water_force, punch_prism, punch_schedule,
                            read_punch_checkpoint, read_punch_csv, run_punch, write_punch_csv)
from dem_core.ridge.builder import ridge_arrays
from dem_core.io.ridgefile import RidgeData
from ridge_plots.punch import plot_punch
from dem_core.config.scene import load_scene
from dem_core.engine.world import WorldBuilder
from tests.support.scene_blocks import EFFECTS, SMALL_PUNCH, TABLE8_ICE

SCENE = f"""
[scene]
name = "punch_plates"
kind = "punch"
seed = 1
{EFFECTS}

[water]
density = 1000.0
drag_coefficient = 1.0

[ridge]
width_waterline = 0.50
keel_width = 0.35
keel_height = 0.10
length = 0.30
void_fraction = 0.3
rubble_thickness = 0.03
rubble_shape = "box"
box_length = 0.08
box_width = 0.08
{TABLE8_ICE}
level_ice_thickness = 0.005

{SMALL_PUNCH}

[output]
csv_every = 20
"""
PLATE = (0.08, 0.08, 0.03)
GAP = 2e-4


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("punch") / "plates.toml"
    path.write_text(SCENE)
    return load_scene(path)


def _plate_keel(scene):
    """3 x 3 x 3 box plates stacked under the level ice, centred on the punch axis."""
    r = scene.ridge
    z_ice = r.level_ice_underside(scene.water.density)
    a, b, t = PLATE
    box = np.array([[sx * a / 2, sy * b / 2, sz * t / 2] for sx in (-1, 1) for sy in (-1, 1)
                    for sz in (-1, 1)])
    wb = WorldBuilder()
    for k in range(3):
        for j in range(3):
            for i in range(3):
                centre = (r.center_x + (i - 1) * (a + GAP), r.length / 2 + (j - 1) * (b + GAP),
                          z_ice - GAP - t / 2 - k * (t + GAP))
                wb.add_body(box, position=centre, density=r.ice_density,
                            young_modulus=r.young_modulus, friction=r.friction_coefficient,
                            is_rubble=True)
    world = wb.build()
    keel_depth = -(z_ice - 3 * (t + GAP))
    return RidgeData(arrays=ridge_arrays(world, None),
                     metadata={"scene": scene.name, "seed": 0,
                               "creation": {"keel_depth": keel_depth}}), keel_depth


@pytest.fixture(scope="module")
def punched(scene):
    ridge, keel_depth = _plate_keel(scene)
    return run_punch(scene, ridge), keel_depth


def test_prism_has_the_cylinder_cross_section():
    v = punch_prism(0.18, 1.0, 32)
    ring = v[:32, :2]
    x, y = ring[:, 0], ring[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))   # shoelace
    assert area == pytest.approx(math.pi * 0.09 ** 2, rel=1e-12)
    assert np.ptp(v[:, 2]) == pytest.approx(1.0)


def test_open_water_force_is_weight_minus_buoyancy(scene):
    p = scene.punch
    sched = punch_schedule(scene)
    times = np.linspace(0.0, sched.end_time, 57)
    depth, force = open_water_force(scene, times, sched)
    g, rho = scene.scene.gravity, scene.water.density
    area = math.pi * (p.diameter / 2) ** 2
    submerged = np.clip(depth, 0.0, p.height)
    drag = np.where(depth > 0, 0.5 * rho * scene.water.drag_coefficient * area * p.speed ** 2, 0)
    expected = p.mass * g - rho * g * area * submerged - drag
    np.testing.assert_allclose(force, expected, rtol=1e-12, atol=1e-12 * p.mass * g)
    np.testing.assert_allclose(depth, -(sched.start_z - p.speed * times), atol=1e-15)


def test_punch_run_columns_and_sign_convention(punched, scene):
    res, _ = punched
    c = res.columns
    p = scene.punch
    g, rho = scene.scene.gravity, scene.water.density
    area = math.pi * (p.diameter / 2) ** 2
    # open-water column at the run's depths = the analytic weight minus buoyancy (minus drag)
    submerged = np.clip(c["depth"], 0.0, p.height)
    drag = np.where(c["depth"] > 0, 0.5 * rho * scene.water.drag_coefficient * area
                    * p.speed ** 2, 0.0)
    np.testing.assert_allclose(c["force_open_water"],
                               p.mass * g - rho * g * area * submerged - drag,
                               rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(c["buoyancy"], rho * g * area * submerged, rtol=1e-9, atol=1e-12)
    # force = weight - buoyancy - contact - drag; net = -contact (eq. 45)
    np.testing.assert_allclose(c["force"], p.mass * g - c["buoyancy"] - c["force_contact"]
                               - drag, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(c["force_net"], -c["force_contact"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(c["resistance"], -c["force_net"], rtol=0, atol=0)
    # the descent: uniform, ending stop_depth_below_keel under the keel
    assert np.all(np.diff(c["depth"]) > 0)
    assert c["depth"][-1] == pytest.approx(res.info["end_depth"], abs=scene.output.csv_every
                                           * p.speed * res.info["dt"])


def test_net_force_zero_before_contact_and_resisting_through_the_keel(punched, scene):
    res, keel_depth = punched
    c = res.columns
    r = scene.ridge
    weight = scene.punch.mass * scene.scene.gravity
    top = -r.level_ice_underside(scene.water.density)   # depth of the rubble's top surface
    before = c["depth"] < top - 0.002
    assert before.sum() >= 5
    assert np.max(np.abs(c["force_net"][before])) <= 1e-12 * weight      # no contact at all
    a, b, t = PLATE
    piece_net_buoyancy = (scene.water.density - r.ice_density) * scene.scene.gravity * a * b * t
    inside = (c["depth"] > top + t) & (c["depth"] < keel_depth)
    assert inside.sum() >= 10
    # pushing plates away from the ice, the punch must at least hold one plate's net buoyancy
    assert np.median(c["resistance"][inside]) >= piece_net_buoyancy
    assert np.all(np.isfinite(c["resistance"]))


def test_csv_and_plot_written(punched, tmp_path):
    res, keel_depth = punched
    csv = write_punch_csv(tmp_path / "p.csv", res.with_comment("test"))
    back = read_punch_csv(csv)
    assert list(back) == list(CSV_COLUMNS)
    np.testing.assert_allclose(back["force_net"], res.columns["force_net"], rtol=1e-9,
                               atol=1e-12)
    png = plot_punch(tmp_path / "p.png", res, keel_depth=keel_depth)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["p.csv", "p.png"]


def test_steady_push_of_the_plate_column_equals_its_net_buoyancy_plus_drag(punched, scene):
    """Below the keel the punch carries the central column of 3 plates at constant speed, clear
    of its neighbours: the resistance is their net buoyancy plus their quadratic drag (eq. 16,
    the engine's mean area = surface / 4, C_d = ridge.viscous_damping_coefficient)."""
    res, keel_depth = punched
    c = res.columns
    r = scene.ridge
    a, b, t = PLATE
    volume = a * b * t
    mean_area = (2 * a * b + 2 * a * t + 2 * b * t) / 4.0
    rho, g, v = scene.water.density, scene.scene.gravity, scene.punch.speed
    expected = 3 * ((rho - r.ice_density) * g * volume
                    + 0.5 * rho * r.viscous_damping_coefficient * mean_area * v * v)
    below = c["depth"] > keel_depth + 0.01
    assert below.sum() >= 5
    np.testing.assert_allclose(c["resistance"][below], expected, rtol=0.02)


def _other_kind_checkpoint(tmp_path):
    from dem_core.io.checkpoint import save_checkpoint
    return save_checkpoint(tmp_path / "build_ckpt.npz", "build", "0" * 64, {}, {"x": [1.0]})


def test_checkpoint_continues_bit_for_bit_and_refuses_other_inputs(punched, scene, tmp_path):
    """A punch run stopped part way and continued from its checkpoint gives exactly the rows of
    the uninterrupted run; a checkpoint of other inputs, or a damaged file, is refused."""
    import dataclasses

    from dem_core.io.checkpoint import CheckpointError

    class Interrupt:
        """Progress callback that stops the run (as Ctrl-C or a killed job would) at row 90."""
        rows = 0

        def update(self, sim_time, steps):
            self.rows += 1
            if self.rows == 90:
                self.stopped_at = sim_time
                raise KeyboardInterrupt

    full, _ = punched
    ridge, _ = _plate_keel(scene)
    ckpt = tmp_path / "punch_ckpt.npz"
    interrupt = Interrupt()
    with pytest.raises(KeyboardInterrupt):
        run_punch(scene, ridge, progress=interrupt, checkpoint=ckpt, checkpoint_interval=0.0)
    assert ckpt.exists() and full.columns["time"].size > 90
    # the curve so far, read from the checkpoint, is the uninterrupted run's first 89 rows
    so_far = read_punch_checkpoint(ckpt, scene)
    assert so_far["time"].size == 89
    for name in CSV_COLUMNS:
        np.testing.assert_array_equal(so_far[name], full.columns[name][:89], err_msg=name)
    with pytest.raises(CheckpointError, match="not of a 'punch' run"):
        read_punch_checkpoint(_other_kind_checkpoint(tmp_path), scene)
    rest = run_punch(scene, ridge, checkpoint=ckpt)
    # the last checkpoint is the one written after row 89
    assert 0 < rest.info["resumed_from"] < interrupt.stopped_at
    for name in CSV_COLUMNS:
        np.testing.assert_array_equal(rest.columns[name], full.columns[name], err_msg=name)
    faster = dataclasses.replace(scene, punch=dataclasses.replace(scene.punch,
                                                                  speed=2 * scene.punch.speed))
    with pytest.raises(CheckpointError, match="other inputs"):
        run_punch(faster, ridge, checkpoint=ckpt)
    ckpt.write_bytes(ckpt.read_bytes()[:200])
    with pytest.raises(CheckpointError, match="punch_ckpt.npz"):
        run_punch(scene, ridge, checkpoint=ckpt)
