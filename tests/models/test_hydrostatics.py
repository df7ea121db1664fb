"""Hydrostatic table: against trimesh clipping, Simpson integration of sections, and closed forms
for a box and a Wigley hull."""
import math

import numpy as np
import pytest
import trimesh
from scipy.integrate import simpson

from models.hull import TABLE9_MASS, Hull, HullPart, default_hull_dir, load_hull
from models.hydrostatics import (TABLE_VERSION, Hydrostatics, HydrostaticTable, default_table,
                                 equilibrium, rotation_matrix, submerged_properties, wetted_surface)

RHO, G = 1000.0, 9.81


@pytest.fixture(scope="module")
def hull():
    return load_hull(default_hull_dir())


@pytest.fixture(scope="module")
def table(hull):
    return HydrostaticTable.build(hull)  # the default grid, without touching the on-disk cache


def test_default_table_cache(tmp_path, monkeypatch, table):
    import models.hydrostatics as hs

    monkeypatch.setenv("RIDGE_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(hs, "_DEFAULT_TABLE", None)
    built = default_table()
    files = list(tmp_path.glob("hydrostatics_table9_*.npz"))
    assert len(files) == 1
    monkeypatch.setattr(hs, "_DEFAULT_TABLE", None)
    loaded = default_table()
    assert loaded is not built and loaded.hull.source == str(files[0])
    np.testing.assert_array_equal(loaded.volume, table.volume)
    np.testing.assert_array_equal(loaded.moment_x, table.moment_x)
    # the component with an empty table_file uses this default table
    comp = Hydrostatics()
    comp.set_port("hull", {"z": -0.120})
    comp.initialize(0.0)
    assert comp["force.fz"] == pytest.approx(TABLE9_MASS * G, rel=1e-3)


def _world_meshes(hull, z, pitch, roll):
    R = rotation_matrix(roll, pitch)
    return [trimesh.Trimesh(p.vertices @ R.T + [0, 0, z], p.triangles, process=True) for p in hull.parts]


def _trimesh_submerged(mesh):
    """Part of a convex mesh below z = 0 by trimesh's triangle slicer, closed with the waterplane
    cap (the convex hull of the cut's vertices on z = 0) -> closed trimesh, or None when dry."""
    v, f = trimesh.intersections.slice_faces_plane(mesh.vertices, mesh.faces, [0, 0, -1], [0, 0, 0])[:2]
    if len(f) == 0:
        return None
    sub = trimesh.Trimesh(v, f, process=True)
    on = np.nonzero(np.abs(sub.vertices[:, 2]) < 1e-12)[0]
    if len(on) >= 3:
        # convex cap polygon, collinear cut points kept: sort by angle, counter-clockwise from +z
        rel = sub.vertices[on, :2] - sub.vertices[on, :2].mean(axis=0)
        loop = on[np.argsort(np.arctan2(rel[:, 1], rel[:, 0]))]
        cap = [[loop[0], loop[i], loop[i + 1]] for i in range(1, len(loop) - 1)]
        sub = trimesh.Trimesh(sub.vertices, np.vstack([sub.faces, cap]), process=True)
    assert sub.is_watertight
    return sub


def _trimesh_reference(hull, z, pitch, roll):
    vol, mom = 0.0, np.zeros(3)
    for mesh in _world_meshes(hull, z, pitch, roll):
        sub = _trimesh_submerged(mesh)
        if sub is not None:
            vol += sub.volume
            mom += sub.volume * sub.center_mass
    return vol, mom


def test_exact_clip_matches_trimesh(hull):
    rng = np.random.default_rng(3)
    for _ in range(6):
        z, pitch, roll = rng.uniform(-0.3, 0.05), rng.uniform(-0.12, 0.12), rng.uniform(-0.15, 0.15)
        vol, centroid = submerged_properties(hull, z, pitch, roll)
        ref_vol, ref_mom = _trimesh_reference(hull, z, pitch, roll)
        assert vol == pytest.approx(ref_vol, rel=1e-12)
        np.testing.assert_allclose(centroid, ref_mom / ref_vol, atol=1e-12)


def test_table_matches_trimesh_off_grid(table, hull):
    # Tolerance from the interpolation error: V(z, pitch, roll) is C1 (its z-derivative is the
    # waterplane area), with second-derivative jumps where the waterline crosses a knuckle, so a
    # spline on spacing h (0.02 m, 0.5 deg, 1 deg) has an error ~ h^2/8 |V''|: with |A'| <= ~6 m
    # (waterplane area change per metre heave) that is 0.02^2/8 * 6 = 3e-4 m³ (2e-4 of V); the
    # same bound on S = V * lever (|lever| < 3 m) gives 1e-3 m⁴.
    rng = np.random.default_rng(7)
    for _ in range(12):
        z = rng.uniform(table.z[1], table.z[-2])
        pitch = rng.uniform(-0.1, 0.1)
        roll = rng.uniform(-0.15, 0.15)
        vol, sx, sy = table.volume_moments(z, pitch, roll)
        ref_vol, ref_mom = _trimesh_reference(hull, z, pitch, roll)
        assert abs(vol - ref_vol) < 3e-4
        assert abs(sx - ref_mom[0]) < 1e-3 and abs(sy - ref_mom[1]) < 1e-3
        fz, mx, my = table.evaluate(z, pitch, roll, rho_water=RHO, g=G)
        assert fz == pytest.approx(RHO * G * vol)
        assert mx == pytest.approx(RHO * G * sy) and my == pytest.approx(-RHO * G * sx)


def _convex_polygon_area(points):
    """Shoelace area of the convex polygon through ``points`` (n, 2) (sorted by angle)."""
    rel = points - points.mean(axis=0)
    p = points[np.argsort(np.arctan2(rel[:, 1], rel[:, 0]))]
    return 0.5 * abs(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))


def _simpson_sections(hull, z, pitch, n=201):
    """Submerged volume and first moment in x by Simpson's rule over cross-section areas of each
    part (trimesh plane sections of the trimesh-clipped part), world x stations."""
    vol, mom_x = 0.0, 0.0
    for mesh in _world_meshes(hull, z, pitch, 0.0):
        sub = _trimesh_submerged(mesh)
        if sub is None:
            continue
        x0, x1 = sub.bounds[:, 0]
        xs = np.linspace(x0, x1, n)
        areas = np.zeros(n)
        eps = 1e-6 * (x1 - x0)  # end sections just inside the part (trimesh drops on-plane cuts)
        for i, x in enumerate(np.clip(xs, x0 + eps, x1 - eps)):
            seg = trimesh.intersections.mesh_plane(sub, [1, 0, 0], [x, 0, 0]).reshape(-1, 3)
            if len(seg) >= 3:
                areas[i] = _convex_polygon_area(seg[:, 1:])
        vol += simpson(areas, x=xs)
        mom_x += simpson(areas * xs, x=xs)
    return vol, mom_x


@pytest.mark.parametrize("pitch", [0.0, math.radians(3.0)])
def test_table_matches_simpson_of_sections(table, hull, pitch):
    # Upright, the section area is quadratic within each part and Simpson is exact (agrees to 1e-9).
    # Pitched, the area has slope kinks where the waterline passes part vertices; composite Simpson on
    # 200 intervals per part then errs by O(h^2 |jump of A'|) ~ 1e-4 of V (8e-5 measured at 3 deg).
    z = -0.12
    vol_s, mom_s = _simpson_sections(hull, z, pitch)
    vol, sx, _ = table.volume_moments(z, pitch, 0.0)
    assert vol == pytest.approx(vol_s, rel=3e-4)
    assert sx / vol == pytest.approx(mom_s / vol_s, abs=1e-4)  # LCB relative to the CG [m]


def test_table9_equilibrium_and_wetted_surface(table, hull):
    eq = equilibrium(table, TABLE9_MASS, rho_water=RHO)
    assert eq.volume == pytest.approx(TABLE9_MASS / RHO, rel=1e-9)
    # the hull was designed to float at the Table 9 initial state: CG z = -0.120 m, level
    assert eq.z == pytest.approx(-0.120, abs=0.005)
    assert abs(eq.pitch) < math.radians(0.2)
    assert eq.draft == pytest.approx(0.581, abs=0.005)
    assert eq.gm_t > 0 and eq.gm_l > eq.gm_t
    # GM_T against the waterplane: KB + I_T / V - KG, with I_T from trimesh's waterline section
    vol, centroid = submerged_properties(hull, eq.z, eq.pitch, 0.0)
    pts = np.vstack([trimesh.intersections.mesh_plane(m, [0, 0, 1], [0, 0, 0]).reshape(-1, 3)
                     for m in _world_meshes(hull, eq.z, eq.pitch, 0.0)])
    order = np.argsort(pts[:, 0])
    x, y = pts[order, 0], np.abs(pts[order, 1])
    # waterplane half-breadth is piecewise linear in x: integrate y^3 exactly per linear piece
    xu, idx = np.unique(np.round(x, 9), return_index=True)
    yu = np.array([y[np.round(x, 9) == xv].max() for xv in xu])
    i_t = sum((2 / 3) * (x1 - x0) * (y0**3 + y0**2 * y1 + y0 * y1**2 + y1**3) / 4
              for x0, x1, y0, y1 in zip(xu[:-1], xu[1:], yu[:-1], yu[1:]))
    gm_t_ref = centroid[2] - eq.z + i_t / vol
    assert eq.gm_t == pytest.approx(gm_t_ref, rel=5e-3)
    area = wetted_surface(hull, eq.z, 0.0, 0.0)
    ref = 0.0
    meshes = _world_meshes(hull, eq.z, 0.0, 0.0)
    x_transom = min(m.bounds[0, 0] for m in meshes)
    for mesh in meshes:
        sub = _trimesh_submerged(mesh)
        # outer wetted faces: exclude the waterplane cap and the faces on the parts' shared x-planes
        # (all transverse faces except the transom)
        shared = (np.abs(np.abs(sub.face_normals[:, 0]) - 1) < 1e-9) & (sub.triangles_center[:, 0] > x_transom + 1e-9)
        keep = (np.abs(sub.face_normals[:, 2] - 1) > 1e-9) & ~shared
        ref += sub.area_faces[keep].sum()
    assert area == pytest.approx(ref, rel=1e-9)


def _box_hull(length, beam, depth, kg, split=True):
    box = trimesh.creation.box((length / 2, beam, depth))
    parts = []
    for name, dx in (("aft", -length / 4), ("fore", length / 4)):
        v = np.array(box.vertices) + [dx, 0, depth / 2 - kg]
        parts.append(HullPart(name, v, np.array(box.faces)))
    return Hull(parts)


def test_box_closed_forms():
    L, B, D, KG, T = 4.0, 1.0, 1.0, 0.3, 0.4
    hull = _box_hull(L, B, D, KG)
    z_eq = KG - T
    table = HydrostaticTable.build(hull, np.linspace(z_eq - 0.1, z_eq + 0.1, 9),
                                   np.radians(np.linspace(-4, 4, 9)), np.radians(np.linspace(-6, 6, 9)))
    eq = equilibrium(table, RHO * L * B * T, rho_water=RHO)
    assert eq.z == pytest.approx(z_eq, abs=1e-9)
    assert eq.draft == pytest.approx(T, abs=1e-9)
    assert abs(eq.pitch) < 1e-9
    vol, centroid = submerged_properties(hull, eq.z, 0, 0)
    assert vol == pytest.approx(L * B * T, rel=1e-12)
    np.testing.assert_allclose(centroid, [0, 0, -T / 2], atol=1e-12)
    # wall-sided box: the moment is smooth in the angle, so the spline derivative is ~exact
    assert eq.gm_t == pytest.approx(T / 2 + B**2 / (12 * T) - KG, rel=1e-5)
    assert eq.gm_l == pytest.approx(T / 2 + L**2 / (12 * T) - KG, rel=1e-5)
    # wetted surface: bottom and four sides (the shared face between the halves is not wetted)
    assert wetted_surface(hull, eq.z) == pytest.approx(L * B + 2 * (L + B) * T, rel=1e-12)
    # heeled box (wall-sided formula): M = -rho g V (GM + BM tan^2(phi)/2) sin(phi)
    # at constant displacement the inclined waterline passes through the upright one's centreline point
    phi = math.radians(5.0)
    _, mx, _ = table.evaluate(-(T - KG) * math.cos(phi), 0.0, phi, rho_water=RHO, g=G)
    gm = T / 2 + B**2 / (12 * T) - KG
    assert mx == pytest.approx(-RHO * G * L * B * T * (gm + B**2 / (12 * T) * math.tan(phi)**2 / 2)
                               * math.sin(phi), rel=1e-5)


def _wigley_hull(L, B, T, KG, freeboard, nx, nz):
    """Wigley hull y = B/2 (1 - (2x/L)^2)(1 - (z/T)^2), -T <= z <= 0, wall-sided above z = 0, as
    nx convex slabs (each the convex hull of its two end sections).  The Wigley surface is not
    convex as a whole (its half-breadth is not concave in (x, z)), but every section is convex, so
    slabs are.  Body frame: CG on the centreline at KG above the keel, midship."""
    s = np.linspace(-1, 0, nz + 1)  # z / T
    xs = np.linspace(-L / 2, L / 2, nx + 1)
    parts = []
    for i in range(nx):
        pts = []
        for x in xs[i:i + 2]:
            c = B / 2 * (1 - (2 * x / L) ** 2)
            for zt in s:
                y = max(c * (1 - zt**2), 1e-12)
                pts += [[x, y, zt * T], [x, -y, zt * T]]
            pts += [[x, max(c, 1e-12), freeboard], [x, -max(c, 1e-12), freeboard]]
        mesh = trimesh.convex.convex_hull(np.array(pts) + [0, 0, T - KG])
        parts.append(HullPart(f"slab{i}", np.array(mesh.vertices), np.array(mesh.faces)))
    return Hull(parts)


def test_wigley_closed_forms():
    L, B, T, KG = 4.0, 0.4, 0.25, 0.15
    nx, nz = 80, 24
    hull = _wigley_hull(L, B, T, KG, 0.1, nx, nz)
    # Discretisation bound: chords of a parabola (1 - s^2) with n segments miss 1/(4 n^2) of its area,
    # in z (n = nz) and in x (n = nx / 2 per half; the slabs' hulls bulge the other way by less).
    tol = 1 / (4 * nz**2) + 1 / (4 * (nx / 2) ** 2)
    volume = 4 / 9 * L * B * T
    z_eq = KG - T
    table = HydrostaticTable.build(hull, np.linspace(z_eq - 0.03, z_eq + 0.03, 7),
                                   np.radians(np.linspace(-1.5, 1.5, 7)), np.radians(np.linspace(-3, 3, 7)))
    vol, centroid = submerged_properties(hull, z_eq, 0, 0)
    assert vol == pytest.approx(volume, rel=tol)
    kb = 5 * T / 8
    assert centroid[2] - (z_eq - KG) == pytest.approx(kb, rel=tol)  # keel at z_eq - KG
    assert abs(centroid[0]) < 1e-12  # LCB amidships by symmetry
    eq = equilibrium(table, RHO * volume, rho_water=RHO)
    assert eq.draft == pytest.approx(T, rel=tol)
    bm_t, bm_l = 3 * B**2 / (35 * T), 3 * L**2 / (40 * T)
    # BM ~ (waterplane y^3 or x^2 y integral) / V: errors of y^3 chords are ~3x those of y
    assert eq.gm_t == pytest.approx(kb + bm_t - KG, rel=3 * tol)
    assert eq.gm_l == pytest.approx(kb + bm_l - KG, rel=3 * tol)


def test_save_load_and_version(table, tmp_path):
    path = table.save(tmp_path / "t.npz")
    again = HydrostaticTable.load(path)
    for name in ("z", "pitch", "roll", "volume", "moment_x", "moment_y"):
        np.testing.assert_array_equal(getattr(again, name), getattr(table, name))
    assert again.evaluate(-0.1, 0.02, 0.03) == pytest.approx(table.evaluate(-0.1, 0.02, 0.03), rel=1e-14)
    data = dict(np.load(path, allow_pickle=False))
    data["version"] = np.array(TABLE_VERSION + 1)
    np.savez(tmp_path / "v.npz", **data)
    with pytest.raises(ValueError, match="version"):
        HydrostaticTable.load(tmp_path / "v.npz")
    with pytest.raises(ValueError, match="not found"):
        HydrostaticTable.load(tmp_path / "missing.npz")


def test_component_forces(table, tmp_path):
    path = table.save(tmp_path / "t.npz")
    comp = Hydrostatics(table_file=str(path), rho_water=RHO, g=G)
    eq = equilibrium(table, TABLE9_MASS, rho_water=RHO)
    comp.set_port("hull", {"z": eq.z, "pitch": eq.pitch, "roll": 0.0, "yaw": 0.4})
    comp.initialize(0.0)
    assert comp["force.fz"] == pytest.approx(TABLE9_MASS * G, rel=1e-9)
    assert abs(comp["force.mx"]) < 1e-6 and abs(comp["force.my"]) < 1e-6
    assert comp["force.fx"] == comp["force.fy"] == comp["force.mz"] == 0.0
    # heeled and yawed by 90 deg: the roll-restoring moment turns from -x to -y
    comp.set_port("hull", {"roll": 0.05, "yaw": 0.0})
    assert comp.step(0.0, 0.01)
    mx0, my0 = comp["force.mx"], comp["force.my"]
    assert mx0 < 0
    comp.set_port("hull", {"yaw": math.pi / 2})
    comp.step(0.01, 0.01)
    assert comp["force.my"] == pytest.approx(mx0, rel=1e-9)
    assert comp["force.mx"] == pytest.approx(-my0, rel=1e-9)
    # outside the grid: exact clipping instead of extrapolation
    comp.set_port("hull", {"z": table.z[-1] + 0.05, "roll": 0.0, "yaw": 0.0})
    comp.step(0.02, 0.01)
    ref, _ = submerged_properties(table.hull, table.z[-1] + 0.05, eq.pitch, 0.0)
    assert comp["force.fz"] == pytest.approx(RHO * G * ref, rel=1e-12)
    with pytest.raises(ValueError, match="rho_water"):
        Hydrostatics(rho_water=-1.0)


def test_single_roll_node_table_clips_other_rolls_exactly(hull, table):
    # a scene may sample roll at 0 only: the table then holds roll = 0 and clips any other roll
    small = HydrostaticTable.build(hull, table.z[8:16], table.pitch[12:21], np.array([0.0]))
    z, pitch = 0.5 * (table.z[10] + table.z[11]), 0.5 * (table.pitch[15] + table.pitch[16])
    assert small.volume_moments(z, pitch, 0.0) == pytest.approx(table.volume_moments(z, pitch, 0.0),
                                                                rel=1e-4, abs=1e-6)
    assert small.volume_moments(z, pitch, 0.05) == small.exact(z, pitch, 0.05)


def test_table9_wetted_surface_constant_is_the_mesh_value():
    """models.table9.WETTED_SURFACE (used by the ITTC open-water resistance) is the default hull's
    wetted surface at its floating equilibrium, to the 4 digits it is written with."""
    from models import table9
    from models.hull import default_hull_dir, load_hull
    from models.hydrostatics import default_table, equilibrium, wetted_surface

    eq = equilibrium(default_table(), table9.MASS)
    s = wetted_surface(load_hull(default_hull_dir()), eq.z, eq.pitch, 0.0)
    assert abs(s - table9.WETTED_SURFACE) <= 5e-4
