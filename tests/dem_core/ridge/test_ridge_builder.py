"""Ridge creation (§4.1): grid placement without overlap, the built keel reaches the target
profile (keel depth and porosity recomputed here from the bodies, with scipy rotations and
trimesh volumes), same seed -> same ridge, ridge file round trip of a built ridge. The suite
builds one seed; `python benchmarks/ridge_acceptance.py` runs the acceptance for seeds 1-3."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import ridge_scenes
from dem_core.engine.quaternion import quaternion_to_matrix
from dem_core.ridge.builder import build_ridge, grid_placement, save_built_ridge
from dem_core.io.ridgefile import load_ridge
from dem_core.rubble.shapes import generate_rubble
from dem_core.config.scene import load_scene
from tests.support.scene_blocks import EFFECTS, SMALL_PUNCH, TINY_RIDGE
from tests.support.shipped import REPO_ROOT

# A small ridge of box plates (5 x 4 x 1 cm +-50/10/5 %, ~90 pieces) so a full creation runs in
# seconds; Table 8 materials, the punch_small profile shape (45-degree sides) scaled down, the
# Table 8 void fraction, §4.1's 2 s after the reversal. Built for SEEDS; each must reach the
# profile (keel depth and porosity) within 10 % of the scene's target at the reversal, the end
# of the source's procedure (test_built_ridge_reaches_the_target_profile). One seed in the suite;
# benchmarks/ridge_acceptance.py builds seeds 1-3 (ACCEPTANCE_SEEDS).
SEEDS = (1,)
ACCEPTANCE_SEEDS = (1, 2, 3)
TINY_SCENE = f"""
[scene]
name = "small_ridge"
kind = "punch"
seed = 1
{EFFECTS}

{TINY_RIDGE}

[creation]
method = "planes"
plane_speed = 0.05
reversal_duration = 2.0
max_time = 12.0
# with the rubble's full friction these ~90 plates hold the planes at their force limit 1.8 cm
# short of the width (a stall reversal); the easing lets them reach it
friction_floor = 0.1

{SMALL_PUNCH}

[output]
csv_every = 20
"""


@pytest.fixture(scope="module")
def tiny_scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("tiny") / "tiny.toml"
    path.write_text(TINY_SCENE)
    return load_scene(path)


class EndRecorder:
    """Progress stand-in recording the creation's expected end at each update."""

    def __init__(self):
        self.ends = []

    def update(self, sim_time, steps):
        pass

    def expect_end(self, sim_time):
        self.ends.append(sim_time)


@pytest.fixture(scope="module")
def builds(tiny_scene):
    out = {}
    for seed in SEEDS:
        recorder = EndRecorder()
        out[seed] = build_ridge(tiny_scene, seed=seed, progress=recorder)
        out[seed].expected_ends = recorder.ends
    return out


@pytest.fixture(scope="module")
def built(builds):
    return builds[SEEDS[0]]


def _world_vertices(rubble, positions, quats):
    rot = quaternion_to_matrix(quats)
    owner = np.repeat(np.arange(len(rubble.volume)), np.diff(rubble.vert_offset))
    return np.einsum("nij,nj->ni", rot[owner], rubble.flat_vertices) + positions[owner]


@pytest.mark.parametrize("orientation", ["aligned", "random"])
def test_grid_placement_is_overlap_free_submerged_and_within_the_width(orientation):
    scene = load_scene(ridge_scenes.scene_path("punch_small.toml"))
    n = scene.particle_count()
    kw = scene.rubble_kwargs()
    rubble = generate_rubble(n, kw.pop("thickness"), **kw)
    pos, quat, info = grid_placement(rubble, scene, orientation=orientation)
    verts = _world_vertices(rubble, pos, quat)
    vo = rubble.vert_offset
    lo = np.minimum.reduceat(verts, vo[:-1], axis=0)
    hi = np.maximum.reduceat(verts, vo[:-1], axis=0)
    # independent no-overlap certificate: disjoint world AABBs (aligned) or disjoint spheres of
    # diameter d_max (eq. 44) about the AABB centres (any orientation)
    i, j = np.triu_indices(n, 1)
    if orientation == "aligned":
        apart = np.any((hi[i] < lo[j]) | (hi[j] < lo[i]), axis=1)
        assert np.all(apart)
    else:
        body_lo = np.minimum.reduceat(rubble.flat_vertices, vo[:-1], axis=0)
        body_hi = np.maximum.reduceat(rubble.flat_vertices, vo[:-1], axis=0)
        centre = pos + np.einsum("nij,nj->ni", quaternion_to_matrix(quat),
                                 0.5 * (body_lo + body_hi))
        owner = np.repeat(np.arange(n), np.diff(vo))
        radius = np.zeros(n)
        np.maximum.at(radius, owner, np.linalg.norm(verts - centre[owner], axis=1))
        assert np.all(radius <= 0.5 * info["d_max"] * (1 + 1e-12))
        assert np.all(np.linalg.norm(centre[i] - centre[j], axis=1) > radius[i] + radius[j])
    z_ice = scene.ridge.level_ice_underside(scene.water.density)
    assert verts[:, 2].max() < z_ice                                   # all submerged
    r = scene.ridge
    assert verts[:, 1].min() > 0.0 and verts[:, 1].max() < r.length    # between the end walls
    centre_x = 0.5 * (lo[:, 0] + hi[:, 0])
    assert np.all(np.abs(centre_x - r.center_x) <= 0.5 * r.width_waterline)
    assert info["per_row"] == int(r.width_waterline // info["cell"][0])


@pytest.mark.parametrize("name", ["punch_180.toml", "punch_small.toml"])
def test_profile_fill_shares_the_pieces_by_the_profile_depth_under_each_column(name):
    """Default fill: column i of the grid holds n x (mean profile depth over the column) /
    (sum over columns) pieces, to within one (rounding); uniform fill: even columns."""
    from scipy.integrate import quad

    scene = load_scene(ridge_scenes.scene_path(name))
    r = scene.ridge
    kw = scene.rubble_kwargs()
    rubble = generate_rubble(min(scene.particle_count(), 600), kw.pop("thickness"), **kw)
    n = len(rubble.volume)
    pos, quat, info = grid_placement(rubble, scene)
    z_ice = r.level_ice_underside(scene.water.density)

    def depth(x):       # trapezoid under the ice: keel bottom within the keel width, side lines
        half = abs(x - r.center_x)
        if half <= r.keel_width / 2:
            return z_ice + r.keel_height
        z_side = -r.keel_height * (r.width_waterline / 2 - half) / (
            (r.width_waterline - r.keel_width) / 2)
        return max(z_ice - z_side, 0.0)

    pitch = info["pitch"][0]
    edges = r.center_x - r.width_waterline / 2 + pitch * np.arange(info["per_row"] + 1)
    mean_depth = np.array([quad(depth, a, b, points=[r.center_x - r.keel_width / 2,
                                                     r.center_x + r.keel_width / 2])[0] / pitch
                           for a, b in zip(edges[:-1], edges[1:])])
    share = n * mean_depth / mean_depth.sum()
    quota = np.array(info["column_quota"])
    assert quota.sum() == n and np.all(np.abs(quota - share) < 1.0)
    # the pieces are in the columns the quota says, the middle ones stacked deeper
    column = np.clip(np.floor((pos[:, 0] - edges[0]) / pitch), 0, info["per_row"] - 1)
    np.testing.assert_array_equal(np.bincount(column.astype(int), minlength=quota.size), quota)
    deepest = column == np.argmax(quota)
    assert pos[deepest, 2].min() < pos[~deepest, 2].min()
    even = grid_placement(rubble, scene, fill="uniform")[2]["column_quota"]
    assert max(even) - min(even) <= 1
    with pytest.raises(ValueError, match="fill"):
        grid_placement(rubble, scene, fill="heap")


def _assert_profile_within_10_percent(stats, ridge):
    """Issue 4 acceptance: keel depth and porosity within 10 % of the scene's target."""
    assert abs(stats["keel_depth"] - ridge.keel_height) <= 0.10 * ridge.keel_height
    assert abs(stats["porosity"] - ridge.void_fraction) <= 0.10 * ridge.void_fraction


def independent_profile(world, scene, d_max):
    """Keel depth and porosity of a built ridge recomputed from its bodies, without the
    builder's code: world vertices by scipy rotations, piece volumes by trimesh convex hulls,
    the rules of dem_core.ridge.profile's docstring (keel depth: P95 of the lowest-vertex depths
    of the pieces in the central strip; porosity: 1 - solid / the trapezoid through the widths
    of the top and bottom bands, from the ice underside to the keel depth)."""
    import trimesh
    from scipy.spatial.transform import Rotation

    r, g = scene.ridge, world.geometry
    rubble = np.flatnonzero(world.is_rubble)
    z_top = -r.ice_density / scene.water.density * r.level_ice_thickness
    pieces, volume = [], 0.0
    for b in rubble:
        local = g.vertices[g.vert_offset[b]:g.vert_offset[b + 1]]
        w, x, y, z = world.quaternion[b]
        pieces.append(local @ Rotation.from_quat([x, y, z, w]).as_matrix().T + world.position[b])
        volume += trimesh.convex.convex_hull(local).volume
    lowest = np.array([-p[:, 2].min() for p in pieces])
    strip = np.abs(world.position[rubble, 0] - r.center_x) <= 0.5 * max(r.keel_width, d_max)
    keel_depth = float(np.percentile(lowest[strip], 95.0))
    verts = np.vstack(pieces)
    t = r.rubble_thickness

    def band_width(z_lo, z_hi):
        x = verts[(verts[:, 2] >= z_lo) & (verts[:, 2] <= z_hi), 0]
        lo, hi = np.percentile(x, [2.5, 97.5])
        return (hi - lo) / 0.95

    top, bottom = band_width(z_top - t, z_top + 1e-9), band_width(-keel_depth, -keel_depth + t)
    height = keel_depth + z_top
    slope = (top - bottom) / (2.0 * (height - t))
    area = 0.5 * ((top + slope * t) + max(bottom - slope * t, 0.0)) * height
    return dict(keel_depth=keel_depth, porosity=1.0 - volume / (area * r.length))


@pytest.mark.parametrize("seed", SEEDS)
def test_built_ridge_reaches_the_target_profile(builds, tiny_scene, seed):
    build = builds[seed]
    st = build.stats
    r = tiny_scene.ridge
    # §4.1: the planes reverse at the ridge width (waterline distance) for 2 s
    # (reversal_duration); then the walls are off and the run ends once the pack is at rest
    assert st["terminated_by"] == "reversal" and st["reversal_cause"] == "width"
    assert st["free_settle_start"] == pytest.approx(st["reversal_time"]
                                                    + tiny_scene.creation.reversal_duration,
                                                    abs=2 * st["dt"])
    assert st["at_rest"] and st["final_p95_speed"] < st["rest_speed"]
    assert 0.5 <= st["free_settle_time"] <= 6.0
    assert st["simulated_time"] == pytest.approx(st["free_settle_start"]
                                                 + st["free_settle_time"], abs=1e-12)
    # issue 4's 10 % at the end of the source's procedure (§4.1: the reversal). The free
    # settling that follows (not in the source) lets this squeezed pack extrude downward and
    # loosen: seeds 1-6 of these ~90 plates read at the reversal depth +0.7..+3.3 %, at rest
    # +1.5..+12.4 % and porosity +4..+12 % (numba 0.68.1, numpy 2.4.6; 2026-12-25), a chaotic
    # figure that one seed cannot pin within 10 %; the 5 % acceptance of the default method
    # (mould) on real profiles is benchmarks/ridge_acceptance.py's
    _assert_profile_within_10_percent(st["profile_at_reversal"], r)
    assert st["keel_depth"] >= st["profile_at_reversal"]["keel_depth"] - 0.5 * r.rubble_thickness
    mine = independent_profile(build.world, tiny_scene, st["d_max"])
    assert mine["keel_depth"] == pytest.approx(st["keel_depth"], rel=1e-9)
    assert mine["porosity"] == pytest.approx(st["porosity"], rel=1e-9)
    # the rubble floated up against the level ice: every centroid below its underside, the top
    # layer within one rubble thickness of it (volume-based contacts let a tilted piece's corner
    # poke deeper into a plane, so vertices are not a fair test)
    z_ice = r.level_ice_underside(tiny_scene.water.density)
    world = build.world
    assert world.position[:, 2].max() < z_ice
    assert world.position[:, 2].max() > z_ice - r.rubble_thickness
    assert np.all(world.position[:, 2] > -(r.keel_height + 2 * r.rubble_thickness))
    # solid volume: the generator's own volumes, the scene's (1 - void) x profile volume below
    # the ice underside to within half the largest piece
    assert st["n_particles"] == world.n_bodies
    assert st["solid_volume"] == pytest.approx(float(np.sum(world.volume)), rel=1e-12)
    assert abs(st["solid_volume"] - r.solid_volume(tiny_scene.water.density)) \
        <= 0.5 * float(np.max(world.volume))


def test_friction_floor_bounds_the_easing_and_one_switches_it_off(builds, tiny_scene):
    """creation.friction_floor: the eased friction never drops below floor x mu; with 1 (the
    default) the rubble keeps the scene's mu all through the compaction, checked up to the
    time the eased build reversed (it had eased by then; the two runs are the same until the
    first easing)."""
    mu = tiny_scene.ridge.friction_coefficient
    floor = tiny_scene.creation.friction_floor
    eased = [b.stats["min_compaction_friction"] for b in builds.values()]
    assert all(floor * mu - 1e-12 <= f < mu for f in eased)
    assert load_scene(ridge_scenes.scene_path("punch_small.toml")).creation.friction_floor == 1.0
    no_easing = dataclasses.replace(
        tiny_scene, creation=dataclasses.replace(tiny_scene.creation, friction_floor=1.0))
    eased_reversal = builds[SEEDS[0]].stats["reversal_time"]
    st = build_ridge(no_easing, seed=SEEDS[0], max_time=eased_reversal).stats
    assert st["simulated_time"] == pytest.approx(eased_reversal, abs=st["dt"])
    assert st["min_compaction_friction"] == mu


def test_same_seed_same_ridge_and_other_seed_differs(tiny_scene):
    a = build_ridge(tiny_scene, max_time=0.3).arrays
    b = build_ridge(tiny_scene, max_time=0.3).arrays
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    c = build_ridge(tiny_scene, max_time=0.3, seed=tiny_scene.seed + 1).arrays
    assert not np.array_equal(a["vertices"], c["vertices"])


def test_built_ridge_file_round_trip_is_exact(built, tiny_scene, tmp_path):
    path = save_built_ridge(tmp_path / "tiny.npz", built)
    back = load_ridge(path)
    for name, arr in built.arrays.items():
        np.testing.assert_array_equal(back.arrays[name], arr, err_msg=name)
    meta = back.metadata
    assert meta["scene"] == "small_ridge" and meta["seed"] == SEEDS[0]
    assert meta["creation"]["keel_depth"] == built.stats["keel_depth"]
    assert meta["creation"]["porosity"] == built.stats["porosity"]
    # the mass in the file is density x the body's own (Tonon) volume
    np.testing.assert_allclose(back.mass, back.density * built.world.volume, rtol=1e-12)


def test_interrupted_creation_continues_from_its_checkpoint_bit_for_bit(builds, tiny_scene,
                                                                        tmp_path):
    """Stopped during the compaction (as by Ctrl-C or a killed job) and continued from the
    checkpoint, the creation gives exactly the ridge of the uninterrupted build."""
    from dem_core.io.checkpoint import CheckpointError

    class Interrupt:
        def update(self, sim_time, steps):
            if sim_time > 3.0:          # float-up ends at ~1.9 s, the reversal at ~4.5 s
                raise KeyboardInterrupt

    ckpt = tmp_path / "build_ckpt.npz"
    seed = SEEDS[0]
    with pytest.raises(KeyboardInterrupt):
        build_ridge(tiny_scene, seed=seed, progress=Interrupt(), checkpoint=ckpt,
                    checkpoint_interval=0.0)
    assert ckpt.exists()
    with pytest.raises(CheckpointError, match="other inputs"):
        build_ridge(tiny_scene, seed=seed + 1, checkpoint=ckpt)
    resumed = build_ridge(tiny_scene, seed=seed, checkpoint=ckpt)
    full = builds[seed]
    for name, arr in full.arrays.items():
        np.testing.assert_array_equal(resumed.arrays[name], arr, err_msg=name)
    for key in ("steps", "keel_depth", "porosity", "reversal_time", "float_up_end_time",
                "max_plane_reaction", "crush_hold_checks", "profile_at_reversal"):
        assert resumed.stats[key] == full.stats[key], key


def test_creation_tells_the_progress_bar_its_expected_end(builds, tiny_scene):
    """During the compaction the estimate is the 2 s after the planes reach the width and a
    typical free settling; while settling freely it lies between now and the settling's cap;
    it is never reported before the float-up ends."""
    from dem_core.ridge.creation import _FREE_MAX_TIME
    for build in builds.values():
        st, ends = build.stats, build.expected_ends
        assert ends and st["free_settle_start"] <= ends[-1] <= (st["free_settle_start"]
                                                                 + _FREE_MAX_TIME)
        assert ends[-1] == pytest.approx(st["simulated_time"], abs=2.5)
        assert all(e >= st["float_up_end_time"] + tiny_scene.creation.reversal_duration
                   for e in ends)
        # the estimate a third of the way through was within 30 % of the true end
        assert ends[len(ends) // 3] == pytest.approx(st["simulated_time"], rel=0.3)


def test_expected_end_during_a_stall_is_the_stall_reversal():
    """A stall reverses the planes _STALL_TIME after it began: the width extrapolation (37 s
    here, at the 0.02 m/s seen so far) overshot that end (the source of a 27.4 s estimate for a
    build that ended at 25.7 s). Both add the reversal's 2 s and a typical free settling."""
    from dem_core.ridge.builder import _STALL_TIME, _report_expected_end
    from dem_core.ridge.creation import _FREE_TYPICAL_TIME
    args = dict(phase="compaction", time=10.0, t_reverse=None, reversal_duration=2.0,
                distance=2.0, width=1.5, full_closing_speed=0.04, closing_seen=(5.0, 2.1))
    moving, stalled = EndRecorder(), EndRecorder()
    _report_expected_end(moving, **args)
    _report_expected_end(stalled, t_stalled=9.5, **args)
    assert moving.ends == [pytest.approx(10.0 + 0.5 / 0.02 + 2.0 + _FREE_TYPICAL_TIME)]
    assert stalled.ends == [pytest.approx(9.5 + _STALL_TIME + 2.0 + _FREE_TYPICAL_TIME)]


def _steep_box(method):
    scene = load_scene(ridge_scenes.scene_path("acceptance/steep_box.toml"))
    return dataclasses.replace(scene, creation=dataclasses.replace(scene.creation, method=method))


@pytest.fixture(scope="module")
def steep_box_mould_build():
    return build_ridge(_steep_box("mould"), seed=1)


@pytest.fixture(scope="module")
def steep_box_planes_build():
    return build_ridge(_steep_box("planes"), seed=1)


@pytest.mark.parametrize("method", ["mould", "planes"])
def test_steep_keel_reaches_its_depth_at_rest(method, steep_box_mould_build,
                                              steep_box_planes_build):
    """A triangular keel whose side slope exceeds the friction coefficient (s = 1.8 > mu = 1,
    scenes/acceptance/steep_box.toml; Table 10 has s = 2.17), by either method, at rest with
    its freeze bonds (5 kPa): measured from the pieces' vertices (dem_core.ridge.measure), the
    keel depth is within 5 % and the keel centred within 2 cm (seed 1: mould +3.6 %, planes
    -2.8 %). Without bonds the free settling took the tip: -7.4 / -10.3 %. With the former
    rule of the planes (auxiliary planes at the scene's mu, capped by the body's; planes
    started at the rubble's extremes; reversal at plane_speed) the same seed's planes built a
    keel of porosity 0.590 in its envelope (+7.3 %)."""
    from dem_core.ridge.measure import measure_ridge
    build = steep_box_mould_build if method == "mould" else steep_box_planes_build
    st = build.stats
    assert st["at_rest"] and st["freeze_bonds_intact"] > 0
    # the bonds froze in the mould before its walls moved (mould), or as the walls went (planes)
    if method == "mould":
        assert 0.0 < st["freeze_bonds_time"] < st["reversal_time"]
    else:
        assert st["freeze_bonds_time"] == st["free_settle_start"]
    report = measure_ridge(build.arrays, _steep_box(method)).report
    assert abs(report["keel_depth"]["error_pct"]) <= 5.0, report["keel_depth"]
    assert abs(report["centre_offset_centroid"]["achieved"]) <= 0.02


@pytest.mark.xfail(strict=True, reason=(
    "issue 29, open: with freeze bonds (5 kPa) the planes' keel keeps its depth at rest (-2.8 %; "
    "-10.3 % without), but its porosity is +7.9 % in the envelope and +9.2 % in the target: "
    "the bonds freeze the planes' loose lower keel as it is"))
def test_steep_keel_reaches_its_porosity_with_the_planes(steep_box_planes_build):
    """The steep box by the source's planes (method "planes"): the porosity inside the built
    envelope and inside the target within 5 % at rest (the planes reverse on the width).
    Its widths stay outside 5 % (1/2 depth +8.8 %, 3/4 depth +24 %)."""
    from dem_core.ridge.measure import measure_ridge
    build = steep_box_planes_build
    assert build.stats["reversal_cause"] == "width"
    report = measure_ridge(build.arrays, _steep_box("planes")).report
    for key in ("porosity_envelope", "porosity_target"):
        assert abs(report[key]["error_pct"]) <= 5.0, (key, report[key])


@pytest.fixture(scope="module")
def table10_slice(tmp_path_factory):
    """The Table 10 cross-section (side slope s = 2.17 > mu = 1, 41.5 mm polygon plates) as a
    0.6 m slice (benchmarks/ridge_acceptance.py's "triangle", ~250 pieces), seed 2, built by
    the default method "mould"; (scene, build, ridge file)."""
    import sys
    sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
    from ridge_acceptance import acceptance_scene
    scene = acceptance_scene("triangle")
    assert scene.creation.method == "mould"
    build = build_ridge(scene, seed=2)
    path = save_built_ridge(tmp_path_factory.mktemp("slice") / "slice.npz", build)
    return scene, build, path


def test_mould_slice_ends_at_rest_and_holds_without_the_creation_walls(table10_slice):
    """The creation ends with its walls off and the pack at rest, held by its freeze bonds
    (dem_core.ridge.creation, "Free settling"), so the file is what a structure meets: run 1 s
    more in the structure run's own world (level ice, end walls, the file's bonds;
    benchmarks/ridge_relax.py), measured from the vertices each time, the porosity in the
    envelope and the keel depth move by at most 0.3 points and the RMS shape error by 0.2
    (with bonds: 0.0, 0.1 and 0.0). The loose pack at rest, without bonds, moved 0.7, 0.7 and
    0.3 points in that second; the file of the creation that ended with the walls still
    holding it 3.8, 1.6 and 2.2 (and 5.1 / 10 points in porosity / 1/2-depth width in 2 s)."""
    from ridge_relax import relax
    scene, build, path = table10_slice
    assert build.stats["terminated_by"] == "reversal" and build.stats["at_rest"]
    assert build.stats["final_p95_speed"] < build.stats["rest_speed"]
    from ridge_cli.cmd_build import summary
    assert "walls off: at rest, P95 speed" in summary(build.stats)
    rows = relax(path, ridge_scenes.scene_path("ship_ridge.toml"), 1.0, 1.0,
                 scene.ridge.length)
    (_, start), (_, later) = rows[0], rows[-1]
    assert build.stats["freeze_bonds_intact"] > 0
    for key, points in (("porosity_envelope", 0.3), ("keel_depth", 0.3)):
        assert abs(later[key]["error_pct"] - start[key]["error_pct"]) <= points, (
            key, start[key], later[key])
    assert abs(later["rms_shape_error"]["achieved"]
               - start["rms_shape_error"]["achieved"]) <= 0.2


@pytest.mark.xfail(strict=True, reason=(
    "issue 29, open: with the bonds frozen in the mould seed 2 reads 1/2-depth width -6.1 % "
    "and 3/4 +6.3 % at rest (-1.7 / +4.7 % as the walls went: the bonded flanks settle; "
    "bonded as the walls went, 3/4 +8.2 %); the full 3.137 m ridge meets every figure"))
def test_mould_reaches_the_table10_slice_profile(table10_slice):
    """The issue's acceptance on the slice, at rest: measured from the vertices, the keel depth,
    the widths under the ice (the top layer's middle) and at 1/4, 1/2 and 3/4 depth, both
    porosities and the RMS shape error (the outlines' normal distance) within 5 %, the
    centroid within 2 cm. Seed 2; the acceptance benchmark reports seeds 1-3. Strict: it
    fails the suite once it passes, so the marker goes then."""
    from dem_core.ridge.measure import measure_ridge
    scene, build, _ = table10_slice
    assert build.stats["reversal_cause"] == "mould" and build.stats["method"] == "mould"
    report = measure_ridge(build.arrays, scene).report
    for key in ("keel_depth", "width_ice_underside", "width_quarter_depth", "width_half_depth",
                "width_three_quarter_depth", "porosity_envelope", "porosity_target"):
        assert abs(report[key]["error_pct"]) <= 5.0, (key, report[key])
    assert report["rms_shape_error"]["achieved"] <= 5.0
    assert abs(report["centre_offset_centroid"]["achieved"]) <= 0.02


@pytest.mark.xfail(strict=True, reason=(
    "issue 29, open: with the bonds frozen in the mould the keel keeps its depth at rest "
    "(+3.6 %; -7.4 % without bonds), but its 1/4- and 1/2-depth widths are +8.3 / +5.3 % and "
    "its porosity +5.5 % (+1.5 / +3.4 / +4.2 % as the walls went): 50 pieces settling"))
def test_mould_on_the_steep_box_reaches_its_depth_and_fills_its_width_at_its_porosity(
        steep_box_mould_build):
    """The steep box (51 pieces, s = 1.8 > mu) by the mould: keel depth, both porosities and the
    widths at 1/4 and 1/2 depth within 5 %, RMS shape error within 5 % of the keel height,
    centred within 2 cm (seed 1: depth +0.1 %, porosities +4.1 / +4.0 %, RMS 3.0 %). Its depth
    needs the pieces turned into the apex (dem_core.ridge.profile.mould_placement): with flat
    plates only it read -7.8 % (a plate a wide stops a / (2 s) above the apex) and the RMS
    5.5 %. Not asserted: the 3/4-depth width (-4.2 / -16.9 / -6.5 % over seeds 1-3, 9 cm wide
    there, one or two plates) and the width at the ice underside (-0.3..-4.3 %)."""
    from dem_core.ridge.measure import measure_ridge
    scene = _steep_box("mould")
    build = steep_box_mould_build
    assert build.stats["mould_turned_pieces"] >= 1
    report = measure_ridge(build.arrays, scene).report
    for key in ("keel_depth", "porosity_envelope", "porosity_target", "width_quarter_depth",
                "width_half_depth"):
        assert abs(report[key]["error_pct"]) <= 5.0, (key, report[key])
    assert report["rms_shape_error"]["achieved"] <= 5.0
    assert abs(report["centre_offset_centroid"]["achieved"]) <= 0.02


def test_mould_placement_is_inside_the_walls_and_overlap_free():
    """The mould's start: every piece of the draw placed (the solid volume of the profile),
    every vertex inside the level ice, the mould's side walls (the engine's planes: a quarter
    rubble thickness outside the target's side lines here, s = 1.8 <= 1.9) and the keel bottom,
    no two pieces touching (the engine's exact overlap volumes all zero at t = 0), spread over
    the whole profile (pieces in its top and bottom fifth and on both sides of the centre
    line), and the apex's turned pieces among them."""
    from dem_core.ridge.creation import creation_init
    from dem_core.ridge.profile import side_normals, world_vertices
    scene = _steep_box("mould")
    creation, state = creation_init(scene, seed=2)
    r, world, sim = scene.ridge, creation.world, creation.sim
    assert state.phase == "grow" and world.n_bodies == len(creation.rubble.volume)
    verts = world_vertices(world)
    z_u = r.level_ice_underside(scene.water.density)
    n_left, n_right = side_normals(scene)
    half = 0.5 * r.width_waterline + 0.25 * r.rubble_thickness
    for plane, normal, x in ((creation.left, n_left, r.center_x - half),
                             (creation.right, n_right, r.center_x + half)):
        np.testing.assert_allclose(world.plane_normal[plane], normal)
        assert world.plane_offset[plane] == pytest.approx(normal[0] * x)
        assert np.all(verts @ normal > world.plane_offset[plane])
    assert np.all(verts[:, 2] < z_u) and np.all(verts[:, 2] > -r.keel_height)
    assert creation.grid["turned"] >= 1
    sim.step(1)
    assert np.all(sim.pair_volume == 0.0) and not np.any(sim.plane_reactions())
    z = world.position[:, 2]
    depth = r.keel_height + z_u
    assert np.any(z > z_u - 0.2 * depth) and np.any(z < -r.keel_height + 0.2 * depth)
    assert np.any(world.position[:, 0] < r.center_x) and np.any(world.position[:, 0] > r.center_x)


@pytest.mark.parametrize("stop_time", [0.55, 4.0], ids=["growing", "settling_freely"])
def test_mould_creation_continues_from_its_checkpoint_bit_for_bit(tmp_path, stop_time,
                                                                   steep_box_mould_build):
    """Stopped while the pieces grow (the world is rebuilt at each growth stage; 0.55 s: stage 5
    of 10) or while the pack settles with the creation's walls off (from 3.5 s) and continued
    from the checkpoint, the mould creation gives exactly the ridge of the uninterrupted run."""
    scene = _steep_box("mould")

    class Interrupt:
        def update(self, sim_time, steps):
            if sim_time > stop_time:
                raise KeyboardInterrupt

    ckpt = tmp_path / "mould_ckpt.npz"
    with pytest.raises(KeyboardInterrupt):
        build_ridge(scene, seed=1, progress=Interrupt(), checkpoint=ckpt, checkpoint_interval=0.0)
    assert ckpt.exists()
    resumed = build_ridge(scene, seed=1, checkpoint=ckpt)
    full = steep_box_mould_build
    assert full.stats["free_settle_start"] < 4.0 < full.stats["simulated_time"]
    for name, arr in full.arrays.items():
        np.testing.assert_array_equal(resumed.arrays[name], arr, err_msg=name)
    assert resumed.stats["steps"] == full.stats["steps"]
