"""Issue 31 part 3, where the ridge pushes: the per-part and per-region structure loads and the
contact areas come from the pairs the engine resolves (dem_core.engine.simulation
Simulation.track_structure_contacts, structure_part_loads, structure_contacts)."""
import math

import numpy as np
import pytest

from dem_core.engine.simulation import Simulation, SimulationParameters
from dem_core.engine.world import WorldBuilder
from tests.support.shipped import SHIP_SMALL_SCENE, SHIP_SMALL_RIDGE


def box(lx, ly, lz, x0=0.0, y0=0.0, z0=0.0):
    return np.array([[x0 + sx * lx / 2, y0 + sy * ly / 2, z0 + sz * lz / 2]
                     for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])


def _plate_on_pile(depth=1e-3, parts=None, track=True):
    """Three 0.2 x 0.2 x 0.1 m boxes in a row (centres x = -0.3, 0, 0.3 m, tops at z = 0.1 m),
    and a structure over them pushed ``depth`` m into their tops: by default one plate spanning
    x in [-0.45, 0.3] m (covers the first two tops wholly and half the third)."""
    wb = WorldBuilder()
    for x in (-0.3, 0.0, 0.3):
        wb.add_body(box(0.2, 0.2, 0.1), position=(x, 0.0, 0.05), density=900.0,
                    young_modulus=1e6, friction=0.5)
    if parts is None:
        parts = [box(0.75, 0.5, 0.02, x0=-0.075, z0=0.01)]
    s = wb.add_structure(parts, position=(0.0, 0.0, 0.1 - depth), young_modulus=200e9,
                         friction=0.5, name="plate")
    world = wb.build()
    sim = Simulation(world, SimulationParameters(dt=1e-5),
                     effects=("damping", "friction", "ridge_contact"))
    if track:
        sim.track_structure_contacts(region_x=[0.0], bottom_angle_deg=45.0)
    sim.step(0)
    return sim, s


def test_plate_contact_area_is_the_analytic_footprint():
    depth = 1e-3
    sim, s = _plate_on_pile(depth)
    force, area = sim.structure_part_loads()
    # the footprint of the plate on the tops: 0.2 x 0.2 twice and 0.1 x 0.2 once
    footprint = 2 * 0.04 + 0.02
    assert area.shape == (1,)
    assert area[0] == pytest.approx(footprint, rel=1e-3)
    # exactly, the contact law's area |S| (dem_core.engine.overlap): the half-covered box adds its side
    # strip (0.2 m wide, depth high) inside the plate
    exact = 2 * 0.04 + math.hypot(0.02, 0.2 * depth)
    assert area[0] == pytest.approx(exact, rel=1e-9)
    contacts = sim.structure_contacts()
    assert sorted(np.round(contacts["area"], 6)) == pytest.approx([0.02, 0.04, 0.04], rel=1e-3)
    # the contact forces push the plate up; their sum is the structure's force
    total, _ = sim.structure_wrench(s)
    assert total[2] > 0
    assert np.allclose(contacts["force"].sum(axis=0), total, rtol=1e-12, atol=0)
    assert np.allclose(force[0], total, rtol=1e-12, atol=0)
    # regions (bound x = 0 in the plate's frame; bottom: normal within 45 deg of z): the box at
    # x = -0.3 is aft of the bound, those at 0 (centroid x = 0: fore) and 0.3 fore; all bottom
    assert sim.region_area[0] == pytest.approx(0.04, rel=1e-3)          # aft, bottom
    assert sim.region_area[2] == pytest.approx(0.06, rel=1e-3)          # fore, bottom
    assert sim.region_area[1] == sim.region_area[3] == 0.0               # no side contact
    assert np.allclose(sim.region_force.sum(axis=0), total, rtol=1e-12, atol=0)


def test_parts_sum_to_the_total_and_off_is_bit_identical():
    """A structure of two parts (split at x = -0.1 m): the per-part forces sum to the
    structure's force, the areas to the one-part plate's; with the accounting off the forces
    are the same bits."""
    parts = [box(0.35, 0.5, 0.02, x0=-0.275, z0=0.01), box(0.4, 0.5, 0.02, x0=0.1, z0=0.01)]
    on, s = _plate_on_pile(parts=parts)
    off, _ = _plate_on_pile(parts=parts, track=False)
    for sim in (on, off):
        sim.set_structure_motion(s, velocity=(0.0, 0.0, -0.01))
        sim.step(20)
    force, area = on.structure_part_loads()
    total, _ = on.structure_wrench(s)
    assert force.shape == (2, 3) and np.all(area > 0)
    assert np.max(np.abs(force.sum(axis=0) - total)) <= 1e-9 * np.linalg.norm(total)
    assert np.array_equal(on.force, off.force) and np.array_equal(on.world.position,
                                                                   off.world.position)
    assert np.all(off.structure_part_loads()[1] == 0.0)
    with pytest.raises(RuntimeError, match="track_structure_contacts"):
        off.structure_contacts()


def test_track_refuses_bad_regions():
    sim, _ = _plate_on_pile(track=False)
    with pytest.raises(ValueError, match="region_x"):
        sim.track_structure_contacts(region_x=[1.0, 0.5])
    with pytest.raises(ValueError, match="bottom_angle_deg"):
        sim.track_structure_contacts(bottom_angle_deg=120.0)


# -- the ship run (issue 31 part 3): the small ship scene into its shipped ridge ----------------
from pathlib import Path  # noqa: E402
import xml.etree.ElementTree as ET  # noqa: E402

SCENE = SHIP_SMALL_SCENE
T_END = 0.7      # s: the bow meets the rubble of the shipped ridge at about 0.2 s


@pytest.fixture(scope="module")
def ship_runs(tmp_path_factory):
    from ridge_cosim.ship_run import run_ship
    from dem_core.config.scene import load_scene
    from ridge_cli.cmd_ship import shipped_ridge
    scene = load_scene(SCENE)
    maps = tmp_path_factory.mktemp("maps")
    on = run_ship(scene, shipped_ridge(scene), max_time=T_END, loads=True, maps=maps)
    off = run_ship(scene, shipped_ridge(scene), max_time=T_END)
    return on, off, maps


def test_ship_part_and_region_forces_sum_to_the_total(ship_runs):
    from models.scene_hull import scene_hull
    from models.hull_loads import part_names, region_names
    from dem_core.config.scene import load_scene
    on, off, _ = ship_runs
    c = on.columns
    hull = scene_hull(load_scene(SCENE).ship)
    parts, regions = part_names(hull), region_names()
    assert len(parts) == 5 and len(regions) == 8
    for q in ("ridge_fx", "ridge_fz"):
        total = c[q]
        scale = np.max(np.abs(total))
        assert scale > 0.01                              # the bow pushes into the rubble
        for names in (parts, regions):
            summed = sum(c[f"{q}_{n}"] for n in names)
            assert np.max(np.abs(summed - total)) <= 1e-9 * scale
    area_parts = sum(c[f"covered_area_{n}"] for n in parts)
    area_regions = sum(c[f"covered_area_{n}"] for n in regions)
    assert area_parts[-1] > 0 and np.allclose(area_parts, area_regions, rtol=1e-12, atol=0)
    assert c["covered_area_bow"][-1] == pytest.approx(area_parts[-1])   # only the bow so far
    # the totals are the same bits with the accounting on as off
    for name, values in off.columns.items():
        assert np.array_equal(values, c[name]), name


def test_plot_adds_the_per_part_panel(ship_runs, tmp_path):
    import matplotlib.image as mpimg

    from ridge_plots.ship import plot_ship
    on, off, _ = ship_runs
    with_parts = mpimg.imread(plot_ship(tmp_path / "on.png", {"on": on.columns}))
    plain = mpimg.imread(plot_ship(tmp_path / "off.png", {"off": off.columns}))
    assert with_parts.shape[0] == pytest.approx(plain.shape[0] * 4 / 3, rel=0.02)


def test_ship_maps_are_written_on_the_hull(ship_runs):
    on, _, maps = ship_runs
    info = on.info["maps"]
    vtp = Path(info["vtk"])
    assert vtp.parent == maps and Path(info["png"]).stat().st_size > 10_000
    root = ET.parse(vtp).getroot()
    piece = root.find("PolyData/Piece")
    n_cells = int(piece.get("NumberOfPolys"))
    assert n_cells == info["patches"] > 1000
    cell = {a.get("Name"): np.array(a.text.split(), dtype=float)
            for a in piece.find("CellData")}
    assert set(cell) == {"mean_pressure", "covered_fraction", "mean_normal_force"}
    assert all(v.size == n_cells for v in cell.values())
    frac = cell["covered_fraction"]
    assert 0.0 <= frac.min() and frac.max() <= 1.0 and frac.max() > 0
    assert cell["mean_pressure"].max() > 0
    # the mean normal force on the map is of the size of the ridge force (the bow pushes
    # mostly along its normal; the map holds the normal part only)
    assert cell["mean_normal_force"].sum() > 0


def test_cosim_loads_and_maps_come_from_the_ridge_fmu_files(tmp_path, ship_runs):
    """ridge ship --mode cosim --maps: the per-part columns from the ridge FMU's loads_file
    sum to the total, and the maps, sampled inside the FMU and read from its maps_file, are
    drawn on the same patches as the monolithic maps, of the same size."""
    from ridge_cli import main as cli
    from ridge_cosim.ship_run import read_ship_csv
    out = tmp_path / "ship.csv"
    assert cli.main(["ship", str(SCENE), "--mode", "cosim", "--step", "0.01", "--max-time",
                     str(T_END), "-q", "-o", str(out), "--maps", str(tmp_path / "maps")]) == 0
    c = read_ship_csv(out)
    parts = ("stern", "aft_body", "midbody", "forebody", "bow")
    assert np.max(np.abs(c["ridge_fx"])) > 0
    # the CSV rounds to 10 digits
    assert np.allclose(sum(c[f"ridge_fx_{p}"] for p in parts), c["ridge_fx"], rtol=1e-8,
                       atol=1e-12)
    assert c["covered_area_bow"][-1] > 0
    vtp = tmp_path / "maps" / "ship_small_hull_maps.vtp"
    assert (tmp_path / "maps" / "ship_small_hull_maps.png").stat().st_size > 10_000
    piece = ET.parse(vtp).getroot().find("PolyData/Piece")
    cosim = {a.get("Name"): np.array(a.text.split(), dtype=float)
             for a in piece.find("CellData")}
    mono_piece = ET.parse(ship_runs[0].info["maps"]["vtk"]).getroot().find("PolyData/Piece")
    mono = {a.get("Name"): np.array(a.text.split(), dtype=float)
            for a in mono_piece.find("CellData")}
    assert piece.get("NumberOfPolys") == mono_piece.get("NumberOfPolys")
    assert cosim["covered_fraction"].max() > 0 and cosim["mean_pressure"].max() > 0
    # the same maps up to the runs' difference: the co-simulated hull path differs by the
    # coupling error and the FMU's DEM step is H/ceil(H/dt) (samples every 0.01 s); measured
    # on the shipped bonded ridge, patch by patch (L1): mean normal force 2.4 %, covered
    # fraction 1.8 % at 0.7 s (6.7 / 2.6 % at 0.5 s, where a few contacts, and the bonds they
    # break, still decide the maps). The exact comparison is the next test's.
    for name, tol in (("mean_normal_force", 0.05), ("covered_fraction", 0.08)):
        a, b = cosim[name], mono[name]
        assert np.abs(a - b).sum() <= tol * np.abs(b).sum(), name


def _drive_ridge(step_fn, n_steps: int, h: float, x0: float, vx: float) -> None:
    """Step a ridge element or FMU along the straight path x = x0 + vx t (the other hull
    inputs at their start values): ``step_fn(t, h, x_end)``."""
    for k in range(n_steps):
        step_fn(k * h, h, x0 + vx * (k + 1) * h)


def test_ridge_fmu_maps_are_the_element_s_along_the_same_path(ship_small_fmus, tmp_path):
    """The ridge FMU's maps_file equals, bit for bit, the maps of an in-process ridge element
    of the FMU's own resources (scene, ridge, hull) driven along the same hull path: the same
    code sampling the same contacts, no second physics."""
    import zipfile

    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    from models.hull_maps import HullMaps
    from dem_core.config.scene import load_scene
    from fmu_ridge.build import scene_input_start
    from fmu_ridge.ridge_element import RidgeForceElement
    scene = load_scene(SCENE)
    fmu = ship_small_fmus["ridge"]      # the session's (tests/conftest.py), unzipped here
    unzip = tmp_path / "unzipped"
    zipfile.ZipFile(fmu).extractall(unzip)
    res = unzip / "resources"
    start = scene_input_start(scene)
    x0, vx, h, n = start["hull.x"], start["hull.vx"], 0.01, 22   # the bow meets it at 0.15 s
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip), instanceName="ridge",
                      modelIdentifier=md.coSimulation.modelIdentifier)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.setString([vr["maps_file"]], [str(tmp_path / "fmu_maps.npz")])
    slave.setInteger([vr["maps_every"]], [7])
    slave.enterInitializationMode()
    slave.exitInitializationMode()

    def fmu_step(t, dt, x):
        slave.setReal([vr["hull.x"]], [x])
        slave.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
    _drive_ridge(fmu_step, n, h, x0, vx)
    fx_fmu = slave.getReal([vr["force.fx"]])[0]
    slave.terminate()
    slave.freeInstance()

    element = RidgeForceElement(scene_file=str(res / "scene.toml"),
                                ridge_file=str(res / "ridge.npz"), hull_dir=str(res / "hull"),
                                maps_every=7, maps_file=str(tmp_path / "element_maps.npz"))
    for name, value in start.items():
        element[name] = value
    element.initialize(0.0)

    def element_step(t, dt, x):
        element["hull.x"] = x
        assert element.step(t, dt)
    _drive_ridge(element_step, n, h, x0, vx)
    assert element["force.fx"] == fx_fmu and fx_fmu != 0.0        # the bow is in the rubble
    a, b = HullMaps.load(tmp_path / "fmu_maps.npz"), HullMaps.load(tmp_path / "element_maps.npz")
    assert a.samples == b.samples == 1 + element["dem_steps"] // 7
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.triangles, b.triangles)
    assert np.array_equal(a.force_sum, b.force_sum) and a.force_sum.sum() > 0
    assert np.array_equal(a.covered_count, b.covered_count) and a.covered_count.max() > 0
    # the sums are in the element's state: a master that rolls back gets them back, and the
    # file follows at the next step
    state = element.get_state()
    element_step(element.time, h, x0 + vx * (n + 1) * h)
    assert element.maps.samples > b.samples
    element.set_state(state)
    assert element.maps.samples == b.samples
    assert np.array_equal(element.maps.force_sum, b.force_sum)
    element_step(element.time, h, x0 + vx * (n + 1) * h)
    assert HullMaps.load(tmp_path / "element_maps.npz").samples == element.maps.samples
    # a step the DEM refuses half-way (after samples were taken) leaves the sums as they were
    from dem_core.engine.errors import SimulationError
    before, step, calls = element.maps.state(), element.sim.step, []

    def failing(k):
        calls.append(k)
        if len(calls) == 30:
            raise SimulationError(-1, element.sim.time, "refused for the test")
        return step(k)
    element.sim.step = failing
    element["hull.x"] = x0 + vx * (n + 2) * h
    assert not element.step(element.time, h) and len(calls) == 30
    after = element.maps.state()
    assert all(np.array_equal(before[k], after[k]) for k in before)


def test_region_bounds_are_checked():
    from dem_core.config.scene import load_scene
    from dem_core.config.scene_fields import SceneError
    text = SCENE.read_text().replace("[ship]", "[ship]\nregion_bounds = [0.5, 0.4, 0.8]", 1)
    path = Path(__import__("tempfile").mkdtemp()) / "ship_small.toml"
    path.write_text(text)
    with pytest.raises(SceneError, match="region_bounds"):
        load_scene(path)


def test_mesh_hull_regions_and_maps_sum_to_the_total(tmp_path, monkeypatch):
    """The Table 9 hull written as one STL and read back as the scene's mesh hull (the mesh
    path of issue 31 part 1): the per-part and per-region forces sum to the total to 1e-9
    relative, and the maps are drawn on the mesh itself."""
    import tomllib

    from ridge_cosim.ship_run import run_ship
    from dem_core.config.scene import load_scene, scene_toml
    from models.hull_mesh import parametric_hull_mesh
    from models.hull_loads import load_columns
    from models.scene_hull import scene_hull
    monkeypatch.setenv("RIDGE_CACHE_DIR", str(tmp_path / "cache"))
    parametric_hull_mesh().export(tmp_path / "table9_hull.stl")
    with open(SCENE, "rb") as fh:
        data = tomllib.load(fh)
    data["ship"].pop("subpart_count")
    data["ship"].update(hull="table9_hull.stl", hull_waterline=0.0)
    path = tmp_path / "scene.toml"
    path.write_text(scene_toml(data), encoding="utf-8")
    scene = load_scene(path)
    hull = scene_hull(scene.ship)
    assert hull.mesh is not None
    result = run_ship(scene, SHIP_SMALL_RIDGE, max_time=T_END,
                      loads=True, maps=tmp_path / "maps")
    c = result.columns
    names = sorted({col.split("_", 2)[2] for col in load_columns(hull)})
    regions = [n for n in names if n.endswith(("_bottom", "_side"))]
    parts = [n for n in names if n not in regions]
    assert len(regions) == 8 and len(parts) == len(hull.parts)
    for q in ("ridge_fx", "ridge_fz"):
        scale = np.max(np.abs(c[q]))
        assert scale > 0.01
        for group in (parts, regions):
            assert np.max(np.abs(sum(c[f"{q}_{n}"] for n in group) - c[q])) <= 1e-9 * scale
    assert result.info["maps"]["patches"] >= len(hull.mesh.triangles)
