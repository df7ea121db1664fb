"""The profile measured from vertices (dem_core.ridge.measure) against analytic packings of boxes
built here (no engine, no builder): a triangle (keel width 0) of layers of full-width boxes with
gaps along y, a trapezoid of columns of boxes with gaps along x, the triangle shifted, a too
shallow triangle, randomly rotated boxes for the volume; and `ridge inspect` on the shipped small
ridge (a file built before the measurement existed).

Tolerances, from the lattices: boxes in layers DZ = 5 mm high (touching in z), row edges of the
measurement on the ice underside, so a layer is one row (5 mm cells) or two (2.5 mm). A layer's
width is the target's at the layer middle and the target is linear in z, so the widths read
between row centres are the target's up to the x sampling of the side faces (cell / 2 per side),
s DZ where two rows share a layer (s = the side's half-width per unit depth), and for the column
lattice half a column pitch per side (the nearest whole number of columns). Depth: the bottom
face lies at the target depth and the measurement is exact in z (1e-9 m). Porosities against
the lattice's own figures (the solid over the staircase envelope; the ice inside the target
trapezoid integrated here layer by layer), to the x-y sampling: exact for the full-width layers
(their y pitch, 4.7 cells, spreads the boxes' phases on the grid evenly; 1e-3), 1 % for 2 cell
wide columns; the ice volume within 0.2 % (full-width layers) and 1 % (columns).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from dem_core.ridge.measure import format_profile_report, measure_profile
from dem_core.config.scene import RidgeParams

CELL = 0.005
DZ = 0.005          # layer height of the lattices (boxes touch in z)
RHO_W = 1000.0


def _ridge(**kw) -> RidgeParams:
    """A target profile: 0.8 m x 0.2 m keel, 0.4 m long, ice underside at z_u = -5 mm."""
    base = dict(width_waterline=0.8, keel_width=0.0, keel_height=0.2, length=0.4, center_x=0.5,
                void_fraction=0.55, rubble_thickness=0.02, ice_density=900.0,
                young_modulus=9.09e4, bending_strength=5e4, poisson_ratio=0.3,
                cohesion_coefficient=1e-4, viscous_damping_coefficient=2.0,
                normal_damping_coefficient=0.2, tangential_dissipation_coefficient=0.2,
                friction_coefficient=1.0, frac=0.1, level_ice_thickness=0.005 / 0.9)
    base.update(kw)
    return RidgeParams(**base)


def _quat_from_axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def _rotate(q, v):
    w, x, y, z = q
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return v @ r.T


# the 12 outward triangles of a box with corners indexed by bits (x, y, z) = (i & 1, i & 2, i & 4)
_BOX_TRIANGLES = np.array([[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6],     # z-, z+
                           [0, 1, 5], [0, 5, 4], [2, 6, 7], [2, 7, 3],     # y-, y+
                           [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]])    # x-, x+


def _bodies(boxes, quaternions=None) -> dict:
    """Ridge-file arrays of boxes given as rows (x0, x1, y0, y1, z0, z1): axis aligned, or,
    with ``quaternions``, boxes of those sizes about those centres, rotated by them."""
    boxes = np.asarray(boxes, float)
    n = len(boxes)
    centre = np.stack([boxes[:, 0] + boxes[:, 1], boxes[:, 2] + boxes[:, 3],
                       boxes[:, 4] + boxes[:, 5]], axis=1) / 2
    half = np.stack([boxes[:, 1] - boxes[:, 0], boxes[:, 3] - boxes[:, 2],
                     boxes[:, 5] - boxes[:, 4]], axis=1) / 2
    bits = np.array([[(i & 1) * 2 - 1, ((i >> 1) & 1) * 2 - 1, ((i >> 2) & 1) * 2 - 1]
                     for i in range(8)], float)
    verts = (bits[None, :, :] * half[:, None, :]).reshape(-1, 3)
    if quaternions is None:
        quaternions = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    else:
        quaternions = np.asarray(quaternions, float)
    tris = (_BOX_TRIANGLES[None, :, :] + 8 * np.arange(n)[:, None, None]).reshape(-1, 3)
    return dict(position=centre, quaternion=quaternions, vertices=verts,
                vert_offset=8 * np.arange(n + 1), triangles=tris.astype(np.int64),
                tri_offset=12 * np.arange(n + 1))


def _triangle_lattice(ridge, *, depth=None, shift=0.0, slots=17, solid=0.45, dz=DZ):
    """Layers ``dz`` high from the ice underside down to ``depth`` (default keel_height), each one
    box per y-slot spanning the target's width at the layer middle (of a triangle ``depth``
    deep with the same waterline width); ``slots`` slots along the length (17: a pitch of
    4.7 cells, incommensurate with the grid), each ``solid`` x its length filled."""
    z_u = ridge.level_ice_underside(RHO_W)
    depth = ridge.keel_height if depth is None else depth
    n_layers = int(round((depth + z_u) / dz))
    assert abs(n_layers * dz - (depth + z_u)) < 1e-12
    cx = ridge.center_x + shift
    pitch_y = ridge.length / slots
    boxes = []
    for k in range(n_layers):
        z1 = z_u - k * dz
        z_mid = z1 - dz / 2
        hw = 0.5 * ridge.width_waterline * (1 - (-z_mid) / depth)
        for j in range(slots):
            y0 = j * pitch_y + 0.0031          # off the grid's y edges
            boxes.append((cx - hw, cx + hw, y0, y0 + solid * pitch_y, z1 - dz, z1))
    return boxes


PITCH_X = 0.0213    # incommensurate with the grid
GAP_X = 0.0107      # solid x fraction 1 - GAP_X / PITCH_X = 0.498


def _trapezoid_lattice(ridge):
    """Layers DZ high of boxes the whole ridge length long, PITCH_X apart in x with GAP_X gaps;
    per layer the odd or even count of boxes whose extent is nearest the target width at the
    layer middle, centred on center_x."""
    z_u = ridge.level_ice_underside(RHO_W)
    n_layers = int(round((ridge.keel_height + z_u) / DZ))
    boxes = []
    for k in range(n_layers):
        z1 = z_u - k * DZ
        width = 2 * ridge.half_width_at(z1 - DZ / 2)
        n = int(round((width + GAP_X) / PITCH_X))
        x0 = ridge.center_x - 0.5 * (n * PITCH_X - GAP_X)
        for i in range(n):
            a = x0 + i * PITCH_X
            boxes.append((a, a + PITCH_X - GAP_X, 0.0, ridge.length, z1 - DZ, z1))
    return boxes


def _envelope_porosity(boxes, ridge):
    """1 - solid / staircase envelope (per layer from the first box's left face to the last
    box's right face, times the length)."""
    b = np.asarray(boxes)
    layers = {}
    for x0, x1, y0, y1, z0, z1 in b:
        lo, hi, solid = layers.get(z1, (np.inf, -np.inf, 0.0))
        layers[z1] = (min(lo, x0), max(hi, x1), solid + (x1 - x0) * (y1 - y0))
    envelope = sum((hi - lo) * ridge.length for lo, hi, _ in layers.values())
    return 1 - sum(solid for _, _, solid in layers.values()) / envelope


def _target_porosity(boxes, ridge, sub=64):
    """1 - (ice of the boxes inside the target trapezoid, integrated over ``sub`` slices of each
    box's height) / the target's volume."""
    b = np.asarray(boxes)
    z_u, H = ridge.level_ice_underside(RHO_W), ridge.keel_height
    t = (np.arange(sub) + 0.5) / sub
    z = b[:, 4, None] + t[None, :] * (b[:, 5] - b[:, 4])[:, None]        # (boxes, slices)
    inside = (z <= z_u) & (z >= -H)
    hw = 0.5 * ridge.width_waterline + (-z / H) * 0.5 * (ridge.keel_width
                                                          - ridge.width_waterline)
    cx = ridge.center_x
    overlap = np.clip(np.minimum(b[:, 1, None], cx + hw) - np.maximum(b[:, 0, None], cx - hw),
                      0.0, None)
    ice = np.sum(np.where(inside, overlap, 0.0) * ((b[:, 3] - b[:, 2])
                                                    * (b[:, 5] - b[:, 4]))[:, None]) / sub
    return 1 - ice / ridge.rubble_profile_volume(RHO_W)


def _volume(boxes):
    b = np.asarray(boxes)
    return float(np.sum((b[:, 1] - b[:, 0]) * (b[:, 3] - b[:, 2]) * (b[:, 5] - b[:, 4])))


def _check_widths(rep, tol):
    for key in ("width_ice_underside", "width_quarter_depth", "width_half_depth",
                "width_three_quarter_depth"):
        fig = rep[key]
        assert abs(fig["achieved"] - fig["target"]) <= tol, (key, fig)


def test_triangle_lattice_depth_widths_porosity_centre_and_no_warning():
    ridge = _ridge()
    boxes = _triangle_lattice(ridge)
    rep = measure_profile(_bodies(boxes), ridge, RHO_W).report
    assert rep["keel_depth"]["achieved"] == pytest.approx(0.2, abs=1e-9)
    assert rep["keel_depth_mean"] == pytest.approx(0.2, abs=1e-9)
    _check_widths(rep, CELL)      # side faces sampled at cell centres: cell / 2 per side
    assert _envelope_porosity(boxes, ridge) == pytest.approx(0.55, abs=1e-12)
    assert rep["porosity_envelope"]["achieved"] == pytest.approx(0.55, abs=1e-3)
    # the staircase misses per layer and side a triangle s DZ^2 / 8 (s = 2) of the target
    expected = _target_porosity(boxes, ridge)
    area = ridge.rubble_profile_area(RHO_W)
    assert expected == pytest.approx(1 - 0.45 * (1 - 39 * 2 * 2.0 * DZ ** 2 / 8 / area),
                                     abs=1e-6)
    assert rep["porosity_target"]["achieved"] == pytest.approx(expected, abs=1e-3)
    assert abs(rep["centre_offset_centroid"]["achieved"]) < 1e-3
    assert abs(rep["centre_offset_half_depth"]["achieved"]) <= CELL / 2
    assert rep["rms_shape_error"]["achieved"] < 100 * CELL / 0.2
    assert rep["ice_volume"] == pytest.approx(_volume(boxes), rel=2e-3)
    assert rep["piece_volume"] == pytest.approx(_volume(boxes), rel=1e-12)
    assert rep["warnings"] == []
    text = format_profile_report(rep)
    assert "WARNING" not in text and "keel depth (P95)" in text


def test_rms_half_width_error_of_a_staircase_of_thick_layers_is_the_sawtooth_figure():
    """Flat layers dz thick, each as wide as the target at its middle: per side the built
    half-width misses the target by a sawtooth of +-s dz / 2 over every layer, whose RMS is
    s dz / (2 sqrt 3); sampled at 8 row centres per layer (cell 5 mm, dz 39 mm) the mean square
    of the uniform ramp is (1 - 1/64) / 3 of its amplitude squared. The side faces are sampled
    at cell centres (cell / 2 per side, against a 22 mm RMS): 5 %."""
    ridge = _ridge()
    dz = 0.039                                  # 5 layers from z_u = -5 mm to the keel
    s = 0.5 * ridge.width_waterline / ridge.keel_height
    rep = measure_profile(_bodies(_triangle_lattice(ridge, dz=dz)), ridge, RHO_W).report
    expected = 0.5 * s * dz * math.sqrt((1 - 1 / 64) / 3) / ridge.keel_height
    assert rep["rms_half_width_error"]["achieved"] == pytest.approx(100 * expected, rel=0.05)
    assert rep["keel_depth"]["achieved"] == pytest.approx(0.2, abs=1e-9)


def test_width_under_the_ice_is_read_at_the_top_layers_middle():
    """Layers as thick as the rubble (dz = t = 39 mm), each as wide as the target at its middle:
    at the top layer's middle (z_u - t/2) the built width is the target's (to the side faces'
    x sampling, cell/2 per side), while the first 5 mm row under the ice is narrower by
    2 s (t - cell) / 2 -- the layer's own thickness against the side line, not a filling error."""
    dz = 0.039
    ridge = _ridge(rubble_thickness=dz)
    s = 0.5 * ridge.width_waterline / ridge.keel_height
    rep = measure_profile(_bodies(_triangle_lattice(ridge, dz=dz)), ridge, RHO_W).report
    z_u = ridge.level_ice_underside(RHO_W)
    under, first = rep["width_ice_underside"], rep["width_first_row"]
    assert under["z"] == pytest.approx(z_u - dz / 2, abs=1e-12)
    assert under["target"] == pytest.approx(2 * ridge.half_width_at(z_u - dz / 2), abs=1e-12)
    assert abs(under["achieved"] - under["target"]) <= CELL
    assert first["z"] == pytest.approx(z_u - CELL / 2, abs=1e-12)
    assert first["target"] - first["achieved"] == pytest.approx(s * (dz - CELL), abs=CELL)
    assert "width under ice (t/2)" in format_profile_report(rep)
    assert not any(w.startswith("width under ice") for w in rep["warnings"])


def _tooth_staircase(ridge, n_full, slots=17, solid=0.45):
    """A half layer dz/2 thick under the ice, as wide as the target at the ice underside, then
    ``n_full`` layers dz thick, each as wide as the target at its middle, the last ending at
    -keel_height. Its half-section crosses the side line at the top, at the middle of every
    vertical and horizontal step and at the tip: 2 n_full + 1 right-angled teeth with legs dz/2
    (vertical) and s dz/2 (horizontal), s the half-width per unit depth. Returns (boxes, dz)."""
    z_u = ridge.level_ice_underside(RHO_W)
    dz = (ridge.keel_height + z_u) / (n_full + 0.5)
    layers = [(z_u, z_u - dz / 2, ridge.half_width_at(z_u))]
    for j in range(n_full):
        top = z_u - dz / 2 - j * dz
        layers.append((top, top - dz, ridge.half_width_at(top - dz / 2)))
    pitch_y = ridge.length / slots
    boxes = [(ridge.center_x - hw, ridge.center_x + hw, j * pitch_y + 0.0031,
              j * pitch_y + 0.0031 + solid * pitch_y, bottom, top)
             for top, bottom, hw in layers for j in range(slots)]
    return boxes, dz


def test_rms_shape_error_of_a_staircase_is_the_teeth_normal_distance():
    """Every tooth is a right triangle with legs a = dz/2, b = s dz/2 and hypotenuse c on the
    side line. From the staircase's legs the distance to the line falls linearly from the
    altitude h = a b / c to 0 (mean square h^2 / 3 over a + b); from the hypotenuse to the
    nearer leg it is min(t b, (1 - t) a) (mean square a^2 b^2 / (3 (a + b)^2) over c). Pooled by
    length: the symmetric RMS. The cell is dz/10 so the layer faces lie on row edges and the box
    ends (half-widths multiples of s dz/2 = 10 cells) on x cell edges: the rows read them exactly.
    The half-width figure of the same staircase reads the horizontal sawtooth, s dz / (2 sqrt 3)
    over the full layers: sqrt(1 + s^2)-ish more."""
    ridge = _ridge()
    boxes, dz = _tooth_staircase(ridge, n_full=4)
    s = 0.5 * ridge.width_waterline / ridge.keel_height
    rep = measure_profile(_bodies(boxes), ridge, RHO_W, cell=dz / 10).report
    a, b = dz / 2, s * dz / 2
    c = math.hypot(a, b)
    h = a * b / c
    mean_square = ((a + b) * h * h / 3 + c * (a * b) ** 2 / (3 * (a + b) ** 2)) / (a + b + c)
    expected = 100 * math.sqrt(mean_square) / ridge.keel_height
    assert rep["rms_shape_error"]["achieved"] == pytest.approx(expected, rel=1e-3)
    assert rep["rms_half_width_error"]["achieved"] > 1.8 * expected


def test_a_flat_bottom_one_row_short_reads_its_height_not_its_width():
    """A box keel (keel_width 0.6 m, side slope 0.5) of full-width layers, the lowest layer left
    out: the bottom is one 5 mm row too high over its 0.3 m half-width and exact elsewhere, so the
    outline's RMS distance is at most the row's height (5 mm, 2.5 % of the keel) times the
    bottom's share of the outline; the half-width figure counts that row with its full 0.3 m."""
    ridge = _ridge(width_waterline=0.8, keel_width=0.6)
    boxes = _trapezoid_full_layers(ridge)
    lowest = min(b[4] for b in boxes)
    short = [b for b in boxes if b[4] > lowest + 1e-12]
    rep = measure_profile(_bodies(short), ridge, RHO_W).report
    full = measure_profile(_bodies(boxes), ridge, RHO_W).report
    share = 0.3 / (0.3 + math.hypot(0.1, ridge.keel_height + ridge.level_ice_underside(RHO_W)))
    assert rep["rms_shape_error"]["achieved"] <= 100 * 0.005 * math.sqrt(share) / 0.2 + 0.2
    assert rep["rms_shape_error"]["achieved"] > full["rms_shape_error"]["achieved"]
    assert rep["rms_half_width_error"]["achieved"] > 100 * 0.3 / math.sqrt(40) / 0.2 * 0.9


def _trapezoid_full_layers(ridge, slots=17, solid=0.45):
    """Layers DZ high, each one box per y-slot as wide as the target at the layer middle."""
    z_u = ridge.level_ice_underside(RHO_W)
    n_layers = int(round((ridge.keel_height + z_u) / DZ))
    pitch_y = ridge.length / slots
    boxes = []
    for k in range(n_layers):
        z1 = z_u - k * DZ
        hw = ridge.half_width_at(z1 - DZ / 2)
        for j in range(slots):
            y0 = j * pitch_y + 0.0031
            boxes.append((ridge.center_x - hw, ridge.center_x + hw, y0, y0 + solid * pitch_y,
                          z1 - DZ, z1))
    return boxes


def test_trapezoid_lattice_with_gaps_across():
    ridge = _ridge(keel_width=0.3, void_fraction=GAP_X / PITCH_X)
    boxes = _trapezoid_lattice(ridge)
    cell = 0.0025            # boxes two cells wide
    rep = measure_profile(_bodies(boxes), ridge, RHO_W, cell=cell).report
    assert rep["keel_depth"]["achieved"] == pytest.approx(0.2, abs=1e-9)
    slope = 0.5 * (0.8 - 0.3) / 0.2
    _check_widths(rep, PITCH_X / 2 + cell + slope * DZ)
    # the envelope spans n columns and n - 1 gaps: denser than the lattice's 1 - GAP / PITCH
    assert rep["porosity_envelope"]["achieved"] == pytest.approx(
        _envelope_porosity(boxes, ridge), rel=0.01)
    assert rep["porosity_target"]["achieved"] == pytest.approx(
        _target_porosity(boxes, ridge), rel=0.01)
    assert abs(rep["centre_offset_centroid"]["achieved"]) <= cell / 2
    assert rep["ice_volume"] == pytest.approx(_volume(boxes), rel=0.01)


def test_shifted_lattice_reports_the_centre_offset():
    ridge = _ridge()
    rep = measure_profile(_bodies(_triangle_lattice(ridge, shift=0.03)), ridge, RHO_W).report
    assert rep["centre_offset_centroid"]["achieved"] == pytest.approx(0.03, abs=1e-3)
    assert rep["centre_offset_half_depth"]["achieved"] == pytest.approx(0.03, abs=CELL / 2)
    assert rep["keel_depth"]["achieved"] == pytest.approx(0.2, abs=1e-9)   # still in the strip
    warned = " ".join(rep["warnings"])
    assert "centre offset (centroid) +3.0 cm" in warned and "keel depth" not in warned
    assert "WARNING:" in format_profile_report(rep)


def test_too_shallow_lattice_warns_on_depth():
    ridge = _ridge()
    rep = measure_profile(_bodies(_triangle_lattice(ridge, depth=0.16)), ridge, RHO_W).report
    assert rep["keel_depth"]["achieved"] == pytest.approx(0.16, abs=1e-9)
    assert rep["keel_depth"]["error_pct"] == pytest.approx(-20.0, abs=1e-6)
    text = format_profile_report(rep)
    warning = [line for line in text.splitlines() if line.startswith("WARNING:")]
    assert len(warning) == 1 and "keel depth (P95) -20.0 %" in warning[0]
    assert "RMS shape error" in warning[0]


def test_measured_volume_of_rotated_boxes_is_the_sum_of_their_volumes():
    rng = np.random.default_rng(7)
    ridge = _ridge()
    boxes, quats = [], []
    for i in range(12):          # a 12 x 10 array of boxes 6 cm apart, each randomly rotated
        for j in range(10):
            size = rng.uniform([0.02, 0.02, 0.01], [0.04, 0.04, 0.02])
            c = np.array([0.2 + 0.06 * i, 0.05 + 0.03 * j, -0.05 - 0.06 * (j % 2)])
            boxes.append(np.ravel(np.stack([c - size / 2, c + size / 2], axis=1)))
            quats.append(_quat_from_axis_angle(rng.normal(size=3), rng.uniform(0, np.pi)))
    bodies = _bodies(boxes, quats)
    rep = measure_profile(bodies, ridge, RHO_W).report
    total = _volume(boxes)
    assert rep["piece_volume"] == pytest.approx(total, rel=1e-12)
    assert rep["ice_volume"] == pytest.approx(total, rel=5e-3)
    assert abs(rep["ice_volume_error_pct"]) < 0.5
    # exact in z: the deepest ice is the lowest vertex to within the column sampling (a vertex
    # between column centres: at most the steepest face slope x a cell diagonal, << 1 cm)
    world = np.concatenate([_rotate(q, bodies["vertices"][8 * k:8 * k + 8])
                            + bodies["position"][k] for k, q in enumerate(quats)])
    assert rep["deepest_ice"] <= -world[:, 2].min() + 1e-12
    assert rep["deepest_ice"] == pytest.approx(-world[:, 2].min(), abs=0.01)


@pytest.mark.parametrize("ridge_file", ["scenes/ridges/ship_small.npz",
                                        "tests/data/ship_small_planes_faa1a59.npz"])
def test_inspect_a_shipped_ridge_prints_the_report_and_plots(ridge_file, tmp_path, capsys):
    """The shipped small ridge (method mould) and the one shipped before it (built by the
    planes at faa1a59, before the profile measurement existed) both print their report (the
    old one with its shape off: RMS shape error above 5 % of the keel height) and plot."""
    from ridge_cli import main as cli
    png = tmp_path / "out.png"
    assert cli.main(["inspect", ridge_file, "--scene", "scenes/ship_small.toml",
                     "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "keel depth (P95)" in out and "porosity in envelope" in out and "WARNING:" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.png"]
    if "planes" in ridge_file:
        assert "RMS shape error" in out.split("WARNING:")[1]
        assert "NOTE: written before creations ended at rest" in out
        assert "freeze bonds: none in the file" in out
    else:
        from dem_core.io.ridgefile import load_ridge
        ridge = load_ridge(ridge_file)
        settled = ridge.metadata["creation"]["free_settle_time"]
        assert (f"when written: settled freely for {settled:.2f} s with the creation's walls "
                "off: at rest, P95 speed") in out
        n_bonds = ridge.arrays["bond_area"].shape[0]
        creation = ridge.metadata["creation"]
        # the creation's bonds, intact ones only
        assert 0 < n_bonds == creation["freeze_bonds_intact"] < creation["freeze_bonds_formed"]
        assert (f"freeze bonds: {n_bonds} in the file ({2 * n_bonds / ridge.n_bodies:.2f} per "
                "piece), simulated by scene 'ship_small' at strength 5000 Pa") in out


def test_inspect_errors_are_one_line(tmp_path, capsys):
    from ridge_cli import main as cli
    cases = [
        (["inspect", str(tmp_path / "missing.npz")], "no such file"),
        (["inspect", str(tmp_path / "bad.npz")], "unreadable or corrupted"),
        (["inspect", str(tmp_path / "other.npz")], "not a ridge file"),
        (["inspect", "scenes/ridges/ship_small.npz", "--scene", "scenes/ship_ridge.toml"],
         "differs from scene 'ship_ridge'"),
        (["inspect", "scenes/ridges/ship_small.npz", "--plot", str(tmp_path / "x.txt")],
         "--plot"),
    ]
    (tmp_path / "bad.npz").write_bytes(b"not a ridge file")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    for argv, words in cases:
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err, err
    assert not (tmp_path / "x.txt").exists()
    # --force measures against another scene all the same (its target: ship_ridge's 0.314 m)
    assert cli.main(["inspect", "scenes/ridges/ship_small.npz", "--scene",
                     "scenes/ship_ridge.toml", "--force"]) == 0
    assert "0.3140 m" in capsys.readouterr().out


def test_build_glue_measures_the_profile_into_json_metadata(tmp_path):
    """What `ridge build` adds (dem_core.ridge.builder.measured_profile into the metadata's
    'profile', cmd_build.profile_text printed), on the shipped small ridge's arrays."""
    import json

    from dem_core.ridge.builder import measured_profile
    from dem_core.io.ridgefile import load_ridge, save_ridge
    from dem_core.config.scene import load_scene
    from ridge_cli.cmd_build import profile_text
    ridge = load_ridge("scenes/ridges/ship_small.npz")
    profile = measured_profile(ridge.arrays, load_scene("scenes/ship_small.toml"))
    assert json.loads(json.dumps(profile, allow_nan=False)) == profile
    assert profile["ice_volume"] == pytest.approx(float(np.sum(ridge.mass / ridge.density)),
                                                  rel=0.005)
    path = save_ridge(tmp_path / "r.npz", ridge.arrays, dict(ridge.metadata, profile=profile))
    stored = load_ridge(path).metadata["profile"]
    assert stored == profile
    text = profile_text(stored)
    assert "keel depth (P95)" in text and "WARNING:" in text
    assert "none (ValueError" in profile_text(
        measured_profile({"position": np.zeros((0, 3))}, load_scene("scenes/ship_small.toml")))
