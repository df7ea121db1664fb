"""Peer comparison with YADE's polyhedral DEM on dense_pack's dry scene.

    python benchmarks/yade_compare.py [--n 200] [--steps 200] [--settle 0.8] [--seed 0]
        [--avg 0.02] [--layer-gap 0.002] [--yade-damping 0.2] [--yade-verlet-dist M]
        [--workdir DIR --yade-max-wall S]

The scene is benchmarks/dense_pack.py --dry: N rubble pieces (20 mm, dem_core.generate_rubble)
shelf-packed in layers --layer-gap m apart (dense_pack.build(layer_gap=...); the first layer
that far above the floor; 0 = dense_pack's own face-to-face start) and dropped on the floor of a
dry box (gravity, 4 walls, no water, Table 8 ice: density 900 kg/m^3, Y = 90.9 kPa, mu = 1.0).
The pieces, their initial world-frame vertices, densities, the box, the material and dt are
written to scene.json; a generated YADE script (yade_scene.py, same folder) builds the same
scene from that file and YADE runs it in batch mode (``yade -n -x -j1 yade_scene.py scene.json
result.json``: no GUI, exit at the end, one OpenMP thread). Both codes then run, from t = 0
and with the same dt:

  1. --settle s of simulated time (untimed; our numba compilation is inside it),
  2. --steps timed steps of the packed state -> particle_steps_per_s = N * steps / wall,
  3. --avg s of simulated time sampled every step (untimed): the time-averaged vertical load on
     the floor and on all five boundaries, divided by the total weight M g. In static
     equilibrium this is exactly 1 in any correct code (the walls carry part of the weight by
     friction, so floor alone may be a little below 1); plus the settled pile's mass-weighted
     mean centroid height z_c (potential energy M g z_c) and kinetic energy, which two correct
     codes should give alike within the packing's randomness.

YADE is ~100x slower (5 to 10 steps/s for N = 200 on a shared core), so the default 0.8 s of
settling (4764 steps) takes YADE ~15 min. With --workdir DIR --yade-max-wall S, YADE saves its
state (O.save) after S s of wall time and the script exits with status 3; the same command
continues from it (our figures are kept in DIR/ours.json meanwhile). The continued YADE run is
not bit for bit the uninterrupted one (YADE's save does not restore every cache), but close.
Each code also reports, at the end:

  - max_overlap_over_volume: the largest overlap volume / the smaller piece's volume over the
    contacts the code applies a force to. (YADE's Ig2_Polyhedra_Polyhedra_PolyhedraGeom keeps a
    pair whose intersection is empty or failed with penetrationVolume = min(V_a, V_b) and
    equivalentPenetrationDepth = 0, and its law then applies no force: that 1.0 is a marker,
    not an overlap, and is left out here and from YADE's "contacts");
  - the pass-through check, the same for both codes, on their final world-frame vertices with
    dem_core.overlap (exact, independent of either code's contact detection):
    max_piece_inside_fraction (the largest sum over the others of V_ij / V_i; 1.0 = a piece
    wholly inside others), max_piece_inside_index, max_pair_overlap_over_volume_geom,
    pass_through_ok (max_piece_inside_fraction <= 0.5), unloaded_overlaps /
    unloaded_overlap_max (overlapping pairs, > 1e-3 of the smaller piece, that carry no force
    in that code);
  - the pile's shape: centroid_z_q10_q50_q90_m, pile_top_m, tilt_deg_mean and
    tilted_over_30deg (angle between a piece's thinnest principal axis and z), and
    pieces_outside_box (centroid below the floor or beyond a wall).

It prints one JSON line per code ({"code": "dem_core", ...}, {"code": "yade", ...}) and a ratio
line {"ratio_particle_steps_per_s": ours / YADE, ...}. It asserts only the pass-through check:
exit status 4 (after all lines) when a piece of either code is more than 50 % inside others.
YADE is not a dependency of this project: install it separately (Debian/Ubuntu: ``apt-get
install yade``); without it the script stops with exit status 2 after saying so.

Measured figures and the investigation of the pile heights: docs/yade_compare.md (the README
quotes its first table).

Mapping of the contact model onto YADE (SI units). YADE's Law2_PolyhedraGeom_PolyhedraPhys_
Volumetric: F_n = k_n V (V the overlap volume, m^3; k_n in N/m^3), k_n = K_a K_b / (K_a + K_b)
with K = PolyhedraMat.young; shear spring k_s = K_a nu_a K_b nu_b / (K_a nu_a + K_b nu_b) (N/m)
with nu = PolyhedraMat.poisson (so "poisson" has units m^2 here); Coulomb cap tan(frictionAngle).
Ours (dem_core.engine.forces): F_n = Y V / Lc, Lc = 4 r_a r_b / (r_a + r_b), r = (3V/4pi)^(1/3) the
volume-equivalent radius; k_t = 0.25 Y Lc; a plane contact has Lc = 4 r. YADE's k_n is a series
combination of per-material values, ours is not, so the mapping is exact for equal pieces only:

  - every piece i gets its own PolyhedraMat with young K_i = Y / r_i (N/m^3) and poisson
    nu_i = r_i^2 (m^2), i.e. K_i nu_i = Y r_i (N/m). A pair then has k_n = Y / (r_a + r_b)
    (ours: Y (r_a + r_b) / (4 r_a r_b); equal for r_a = r_b, YADE softer by the factor
    4 r_a r_b / (r_a + r_b)^2, e.g. 0.89 at r_a = 2 r_b) and k_s = Y r_a r_b / (r_a + r_b)
    (= ours 0.25 Y Lc exactly);
  - the floor and the walls are fixed Polyhedra boxes (YADE's polyhedra law has no plane) with
    young K_w = Y / (3 r_med) and K_w nu_w = 1000 Y r_med, r_med the median piece radius, so a
    piece of radius r_med has k_n = Y / (4 r_med), k_s ~ Y r_med: ours for a plane contact;
  - friction angle atan(1.0) for all materials; density 900 kg/m^3;
  - damping: ours has viscous normal and tangential contact damping (gamma_n = gamma_t = 0.2,
    eq. 8 and 13, a damping ratio of ~0.15 for a face-to-face pair). YADE's polyhedra law has no
    contact damping; its only dissipation besides friction is NewtonIntegrator's Cundall local
    damping, which also damps free fall. --yade-damping sets it (default 0.2: YADE's common
    value; 0 lets the pile ring on the contact springs for far longer than --settle);
  - cohesion: dense_pack's dry scene has a small cohesion between pieces (Y_coh = 1e-4 Y, F =
    Y_coh A0); YADE's law has none. It is internal to the pile and does not change the boundary
    loads at equilibrium;
  - broad phase: YADE's InsertionSortCollider with verletDist = our Verlet skin (0.1 r_med).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

if __name__ == "__main__":  # 2 threads unless set: set it to the free cores
    os.environ.setdefault("NUMBA_NUM_THREADS", "2")

import dense_pack  # noqa: E402
from dem_core.engine.quaternion import quaternion_to_matrix  # noqa: E402

G = 9.81                  # m/s^2, dense_pack / SimulationParameters default gravity
WALL_THICKNESS = 0.05     # m, YADE boxes standing in for our half-space planes
PASS_THROUGH_LIMIT = 0.5  # largest allowed fraction of a piece's volume inside other pieces


def scene_description(sim):
    """The initial scene of dense_pack.build(..., dry=True) as plain numbers (SI)."""
    w = sim.world
    g = w.geometry
    d = sim._dynamic
    rot = quaternion_to_matrix(w.quaternion)
    pieces = []
    for i in d:
        local = g.vertices[g.vert_offset[i]:g.vert_offset[i + 1]]
        pieces.append((local @ rot[i].T + w.position[i]).tolist())
    normal = w.plane_normal
    floor = int(np.flatnonzero(normal[:, 2] > 0.5)[0])
    walls = [int(q) for q in np.flatnonzero(np.abs(normal[:, 2]) < 0.5)]
    half = float(np.max([-w.plane_offset[q] for q in walls]))  # walls n.x + d = 0, d = -half
    for q in walls:
        if not (np.isclose(-w.plane_offset[q], half) and w.plane_offset[floor] == 0.0):
            raise RuntimeError("unexpected dense_pack box: walls not at +-half, floor not z = 0")
    radius = w.lc_radius[d]
    return {
        "vertices": pieces,                              # m, world frame at t = 0
        "density": w.density[d].tolist(),                # kg/m^3
        "radius": radius.tolist(),                       # m, volume-equivalent
        "young": float(np.min(w.young[d])),              # Pa
        "friction": float(np.min(w.friction[d])),        # (-)
        "half": half,                                    # m, walls at x, y = +-half, floor z = 0
        "wall_top": float(max(max(v[2] for v in p) for p in pieces) + 0.1),  # m
        "wall_thickness": WALL_THICKNESS,
        "r_med": float(np.median(radius)),
        "skin": float(sim._skin),                        # m
        "dt": float(sim.dt),                             # s
        "gravity": [0.0, 0.0, -G],
    }


def world_vertices(sim):
    """World-frame vertices (m) of every dynamic piece, a list of (k, 3) arrays."""
    w = sim.world
    g = w.geometry
    rot = quaternion_to_matrix(w.quaternion)
    return [g.vertices[g.vert_offset[i]:g.vert_offset[i + 1]] @ rot[i].T + w.position[i]
            for i in sim._dynamic]


def loaded_pairs(sim):
    """The piece pairs (indices into sim._dynamic) with a contact force (overlap > 0)."""
    k = {int(b): i for i, b in enumerate(sim._dynamic)}
    return [(k[int(a)], k[int(b)]) for a, b, v in zip(sim.pair_a, sim.pair_b, sim.pair_volume)
            if v > 0 and int(a) in k and int(b) in k]


def inside_fractions(vertices):
    """How far the pieces (world-frame vertex arrays) are inside each other, measured the same
    way for both codes on their final geometry with dem_core's exact convex overlap (so it does
    not depend on either code's contact detection: a piece that has passed wholly into another
    and lost its contact is still seen). Returns (max over pieces of sum_j V_ij / V_i, that
    piece, max over pairs of V_ij / min(V_i, V_j), {(i, j): V_ij / min(V_i, V_j)} of the
    overlapping pairs, i < j)."""
    from scipy.spatial import ConvexHull

    from dem_core.engine.overlap import overlap

    v = [np.asarray(p, dtype=float) for p in vertices]
    lo = np.array([p.min(0) for p in v])
    hi = np.array([p.max(0) for p in v])
    vol = np.array([ConvexHull(p).volume for p in v])
    inside = np.zeros(len(v))
    pairs = {}
    for i in range(len(v)):
        js = np.flatnonzero(np.all(lo[i + 1:] < hi[i], axis=1)
                            & np.all(hi[i + 1:] > lo[i], axis=1)) + i + 1
        for j in js:
            vij = overlap(v[i], v[j]).volume
            if vij > 0:
                inside[i] += vij / vol[i]
                inside[j] += vij / vol[j]
                pairs[(i, int(j))] = vij / min(vol[i], vol[j])
    worst = int(np.argmax(inside))
    return float(inside[worst]), worst, float(max(pairs.values(), default=0.0)), pairs


def add_inside_check(result, vertices, loaded_pairs=None):
    """Adds the pass-through check (PASS_THROUGH_LIMIT) to one code's result. loaded_pairs:
    the piece pairs the code applies a contact force to; the overlapping pairs (overlap > 1e-3
    of the smaller piece) missing from it are counted as unloaded_overlaps."""
    frac, worst, pair, pairs = inside_fractions(vertices)
    if loaded_pairs is not None:
        have = {(min(a, b), max(a, b)) for a, b in loaded_pairs}
        missed = [f for ij, f in pairs.items() if f > 1e-3 and ij not in have]
        result["unloaded_overlaps"] = len(missed)
        result["unloaded_overlap_max"] = float(max(missed, default=0.0))
    result["max_piece_inside_fraction"] = frac      # sum over the others, worst piece
    result["max_piece_inside_index"] = worst
    result["max_pair_overlap_over_volume_geom"] = pair
    result["pass_through_ok"] = frac <= PASS_THROUGH_LIMIT
    # shape of the pile: centroid height quantiles, top, and tilt of the pieces (angle between
    # the thinnest principal axis of the vertices and z; 0 = lying flat)
    v = [np.asarray(p, dtype=float) for p in vertices]
    zc = np.array([p[:, 2].mean() for p in v])
    tilt = np.array([np.degrees(np.arccos(min(abs(np.linalg.eigh(np.cov(p.T))[1][2, 0]), 1.0)))
                     for p in v])
    result["centroid_z_q10_q50_q90_m"] = [float(q) for q in np.quantile(zc, [0.1, 0.5, 0.9])]
    result["pile_top_m"] = float(max(p[:, 2].max() for p in v))
    result["tilt_deg_mean"] = float(tilt.mean())
    result["tilted_over_30deg"] = int(np.count_nonzero(tilt > 30.0))
    return result


def run_ours(sim, n_settle, steps, n_avg):
    w = sim.world
    d = sim._dynamic
    mass = w.mass[d]
    weight = float(mass.sum() * G)
    floor = int(np.flatnonzero(w.plane_normal[:, 2] > 0.5)[0])
    t0 = time.perf_counter()
    sim.step(2)                      # compile / load the kernels (part of the settling time)
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim.step(max(n_settle - 2, 0))
    t_settle = time.perf_counter() - t0
    ke_settled = sim.kinetic_energy()
    t0 = time.perf_counter()
    sim.step(steps)
    wall = time.perf_counter() - t0
    contacts = sim.contact_count
    floor_z = all_z = 0.0
    for _ in range(n_avg):
        sim.step(1)
        r = sim.plane_reactions()    # N, force of the bodies on each plane
        floor_z -= r[floor, 2]
        all_z -= r[:, 2].sum()
    zc = float(np.sum(mass * w.position[d, 2]) / mass.sum())
    p = w.position[d]
    half = float(np.max(-w.plane_offset[np.abs(w.plane_normal[:, 2]) < 0.5]))
    outside = int(np.count_nonzero((p[:, 2] < 0) | (np.max(np.abs(p[:, :2]), axis=1) > half)))
    vol = w.volume
    live = sim.pair_volume > 0
    pen = sim.pair_volume[live] / np.minimum(vol[sim.pair_a[live]], vol[sim.pair_b[live]])
    return add_inside_check({
        "code": "dem_core",
        "n": int(d.size),
        "steps": steps,
        "wall_s": round(wall, 4),
        "particle_steps_per_s": round(d.size * steps / wall),
        "contacts": contacts,
        "dt": sim.dt,
        "settle_steps": n_settle,
        "avg_steps": n_avg,
        "t_end_s": sim.time,
        "kinetic_energy_settled_J": ke_settled,
        "kinetic_energy_end_J": sim.kinetic_energy(),
        "weight_N": weight,
        "floor_load_over_weight": floor_z / n_avg / weight,
        "boundary_load_over_weight": all_z / n_avg / weight,
        "mean_centroid_height_m": zc,
        "potential_energy_J": weight * zc,
        "max_overlap_over_volume": float(pen.max(initial=0.0)),
        "pieces_outside_box": outside,
        "compile_s": round(t_compile, 2),
        "settle_s": round(t_settle, 2),
        "threads": int(os.environ.get("NUMBA_NUM_THREADS", "0")),
    }, world_vertices(sim), loaded_pairs(sim))


YADE_SCRIPT = r'''
# Generated by benchmarks/yade_compare.py. Run as
#   yade -n -x -j1 THIS.py scene.json result.json n_settle steps n_avg damping max_wall_s
# If the settling is not done after max_wall_s (> 0) of wall time, the state is saved to
# yade_state.bin.gz next to result.json and result.json says "partial"; the same command then
# continues from that state.
import json, math, os, sys, time
import yade.config
from yade import utils

scene_file, result_file = sys.argv[1], sys.argv[2]
n_settle, steps, n_avg = int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
damping, max_wall = float(sys.argv[6]), float(sys.argv[7])
state_file = os.path.join(os.path.dirname(os.path.abspath(result_file)), "yade_state.bin.gz")
t_start = time.time()
with open(scene_file) as f:
    S = json.load(f)
Y, mu, half, r_med = S["young"], S["friction"], S["half"], S["r_med"]
n = len(S["vertices"])
ids = list(range(n))                 # pieces first, then floor and 4 walls
floor = n
boundaries = list(range(n, n + 5))
resumed = os.path.exists(state_file)
if resumed:
    O.load(state_file)
else:
    for verts, rho, r in zip(S["vertices"], S["density"], S["radius"]):
        mat = O.materials.append(PolyhedraMat(young=Y / r, poisson=r * r, density=rho,
                                              frictionAngle=math.atan(mu)))
        O.bodies.append(utils.polyhedron([Vector3(*v) for v in verts], material=mat, mask=1))
    wall_mat = O.materials.append(PolyhedraMat(young=Y / (3.0 * r_med),
                                               poisson=3000.0 * r_med * r_med, density=1000.0,
                                               frictionAngle=math.atan(mu)))
    t, top = S["wall_thickness"], S["wall_top"]
    o = half + t

    def box(lo, hi):
        v = [Vector3(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
             for z in (lo[2], hi[2])]
        return O.bodies.append(utils.polyhedron(v, fixed=True, material=wall_mat, mask=3))

    box((-o, -o, -t), (o, o, 0.0))                                       # floor, top at z = 0
    box((half, -o, -t), (o, o, top)), box((-o, -o, -t), (-half, o, top))  # x = +-half
    box((-o, half, -t), (o, o, top)), box((-o, -o, -t), (o, -half, top))  # y = +-half
    O.engines = [
        ForceResetter(),
        # the boundary boxes (mask 3) overlap at the corners; bit 2 keeps them from colliding
        InsertionSortCollider([Bo1_Polyhedra_Aabb()], verletDist=S["skin"],
                              avoidSelfInteractionMask=2),
        InteractionLoop([Ig2_Polyhedra_Polyhedra_PolyhedraGeom()],
                        [Ip2_PolyhedraMat_PolyhedraMat_PolyhedraPhys()],
                        [Law2_PolyhedraGeom_PolyhedraPhys_Volumetric()]),
        NewtonIntegrator(damping=damping, gravity=Vector3(*S["gravity"])),
    ]
    O.dt = S["dt"]
assert O.bodies[floor].state.pos[2] < 0 and len(O.bodies) == n + 5
g = -S["gravity"][2]
mass = [O.bodies[i].state.mass for i in ids]
M = sum(mass)
weight = M * g


def loaded(I):
    """A contact the law applies a force to. Ig2_Polyhedra_Polyhedra_PolyhedraGeom keeps an
    existing interaction whose intersection is empty or failed (nan, <= 1e-25 or larger than
    a piece) with penetrationVolume = min(V_a, V_b) and equivalentPenetrationDepth = 0, and
    Law2_..._Volumetric then applies no force: such a volume is a marker, not an overlap."""
    return I.isReal and I.geom.penetrationVolume > 0 and I.geom.equivalentPenetrationDepth > 1e-18


def contacts():
    return sum(1 for I in O.interactions if loaded(I))


t0 = time.time()
while O.iter < n_settle:
    O.run(min(50, n_settle - O.iter), True)
    if max_wall > 0 and time.time() - t_start > max_wall and O.iter < n_settle:
        O.save(state_file)
        with open(result_file, "w") as f:
            json.dump({"code": "yade", "status": "partial", "n": n, "iter": O.iter,
                       "settle_steps": n_settle, "yade_version": yade.config.version}, f)
        sys.exit(0)
t_settle = time.time() - t0
ke_settled = utils.kineticEnergy()   # J, translational + rotational (walls at rest)
t0 = time.time()
O.run(steps, True)
wall = time.time() - t0
n_contacts = contacts()
floor_z = all_z = 0.0
for _ in range(n_avg):
    O.run(1, True)
    floor_z += O.forces.f(floor, sync=True)[2]
    all_z += sum(O.forces.f(b, sync=True)[2] for b in boundaries)
zc = sum(m * O.bodies[i].state.pos[2] for m, i in zip(mass, ids)) / M
vol = [O.bodies[i].shape.GetVolume() for i in ids]
max_pen = 0.0
for I in O.interactions:
    if loaded(I):
        small = min(vol[j] for j in (I.id1, I.id2) if j < n) if min(I.id1, I.id2) < n else 1.0
        max_pen = max(max_pen, I.geom.penetrationVolume / small)
outside = sum(1 for i in ids if O.bodies[i].state.pos[2] < 0
              or max(abs(O.bodies[i].state.pos[0]), abs(O.bodies[i].state.pos[1])) > half)
out = {
    "code": "yade",
    "status": "done",
    "n": n,
    "steps": steps,
    "wall_s": round(wall, 4),
    "particle_steps_per_s": round(n * steps / wall),
    "contacts": n_contacts,
    "dt": O.dt,
    "settle_steps": n_settle,
    "avg_steps": n_avg,
    "t_end_s": O.time,
    "kinetic_energy_settled_J": ke_settled,
    "kinetic_energy_end_J": utils.kineticEnergy(),
    "weight_N": weight,
    "floor_load_over_weight": -floor_z / n_avg / weight,
    "boundary_load_over_weight": -all_z / n_avg / weight,
    "mean_centroid_height_m": zc,
    "potential_energy_J": weight * zc,
    "max_overlap_over_volume": max_pen,
    "pieces_outside_box": outside,
    "resumed": resumed,
    "damping": damping,
    "yade_version": yade.config.version,
    "threads": getattr(O, "numThreads", None),
    "boundary_boundary_interactions": sum(
        1 for I in O.interactions if I.id1 in boundaries and I.id2 in boundaries),
    # world-frame vertices at the end, for the driver's pass-through check
    "loaded_piece_pairs": [[I.id1, I.id2] for I in O.interactions
                           if loaded(I) and I.id1 < n and I.id2 < n],
    "final_vertices": [[list(O.bodies[i].state.pos + O.bodies[i].state.ori * v)
                        for v in O.bodies[i].shape.v] for i in ids],
}
with open(result_file, "w") as f:
    json.dump(out, f)
if os.path.exists(state_file):
    os.remove(state_file)
'''


def run_yade(exe, scene, workdir, n_settle, steps, n_avg, damping, max_wall, timeout):
    scene_file = os.path.join(workdir, "scene.json")
    script = os.path.join(workdir, "yade_scene.py")
    result = os.path.join(workdir, "result.json")
    with open(scene_file, "w") as f:
        json.dump(scene, f)
    with open(script, "w") as f:
        f.write(YADE_SCRIPT)
    if os.path.exists(result):
        os.remove(result)
    cmd = [exe, "-n", "-x", "-j1", script, scene_file, result, str(n_settle), str(steps),
           str(n_avg), repr(damping), repr(max_wall)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("DISPLAY", None)
    try:
        proc = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        raise SystemExit(f"yade_compare: YADE did not finish within {timeout} s "
                         f"(--yade-timeout); its scene is in {workdir}")
    if proc.returncode != 0 or not os.path.exists(result):
        sys.stderr.write(proc.stdout[-4000:] + proc.stderr[-4000:])
        raise SystemExit(f"yade_compare: YADE failed (exit status {proc.returncode}): "
                         f"{' '.join(cmd)}")
    with open(result) as f:
        out = json.load(f)
    if out.get("status") == "done":
        add_inside_check(out, out.pop("final_vertices"), out.pop("loaded_piece_pairs"))
    return out


def _parser():
    """The command line (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="number of rubble pieces (>= 2)")
    ap.add_argument("--steps", type=int, default=200, help="timed steps (>= 1)")
    ap.add_argument("--settle", type=float, default=0.8,
                    help="settling time before the timed block, s (untimed)")
    ap.add_argument("--avg", type=float, default=0.02,
                    help="time over which the boundary loads are averaged after the timed "
                         "block, s (untimed)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--layer-gap", type=float, default=0.002,
                    help="m between the shelf layers (and the first layer and the floor) at "
                         "t = 0, for both codes (dense_pack.build layer_gap; 0 = dense_pack's "
                         "face-to-face start, which YADE's polyhedra intersection mishandles)")
    ap.add_argument("--pack-depth", type=float, default=dense_pack.DRY_PACK_DEPTH,
                    help="m of shelf-packed layers at t = 0 (dense_pack.build pack_depth; "
                         f"default {dense_pack.DRY_PACK_DEPTH}, three layers)")
    ap.add_argument("--yade", default="yade", help="YADE executable (default: yade on PATH)")
    ap.add_argument("--yade-damping", type=float, default=0.2,
                    help="NewtonIntegrator local damping of the YADE run (-)")
    ap.add_argument("--yade-verlet-dist", type=float, default=None,
                    help="InsertionSortCollider.verletDist of the YADE run, m (default: our "
                         "Verlet skin; 0 = collide every step)")
    ap.add_argument("--yade-max-wall", type=float, default=0.0,
                    help="s of wall time after which YADE saves its settling state into "
                         "--workdir and stops; rerun the same command to continue (0 = no "
                         "limit)")
    ap.add_argument("--yade-timeout", type=float, default=7200.0, help="s")
    ap.add_argument("--workdir", default=None,
                    help="folder for scene.json, yade_scene.py, result.json, ours.json and "
                         "the YADE state (default: a temporary folder, removed at the end)")
    return ap


def _check_args(ap, args):
    """Refuses out-of-range options (argparse's error: message and exit status 2)."""
    if args.n < 2 or args.steps < 1 or args.settle < 0 or args.avg < 0:
        ap.error("need --n >= 2, --steps >= 1, --settle >= 0, --avg >= 0")
    if not args.layer_gap >= 0.0:
        ap.error("--layer-gap must be >= 0")
    if not args.pack_depth >= dense_pack.THICKNESS:
        ap.error(f"--pack-depth must be >= the {dense_pack.THICKNESS} m thickness")
    if not 0.0 <= args.yade_damping < 1.0:
        ap.error("--yade-damping must be in [0, 1)")
    if args.yade_max_wall > 0 and not args.workdir:
        ap.error("--yade-max-wall needs --workdir (where the state is kept between runs)")


def _workdir(args, key):
    """(workdir, TemporaryDirectory or None): --workdir, its earlier results dropped when they
    were for another comparison (key.json), or a temporary folder."""
    if not args.workdir:
        tmp = tempfile.TemporaryDirectory(prefix="yade_compare_")
        return tmp.name, tmp
    workdir = args.workdir
    os.makedirs(workdir, exist_ok=True)
    key_file = os.path.join(workdir, "key.json")
    old_key = None
    if os.path.exists(key_file):
        with open(key_file) as f:
            old_key = json.load(f)
    if old_key != key:   # another comparison: start afresh
        for name in ("ours.json", "yade_state.bin.gz", "result.json"):
            if os.path.exists(os.path.join(workdir, name)):
                os.remove(os.path.join(workdir, name))
        with open(key_file, "w") as f:
            json.dump(key, f)
    return workdir, None


def _comparison(args, ours, theirs):
    """The summary line: our figures against YADE's."""
    return {
        "ratio_particle_steps_per_s": round(ours["particle_steps_per_s"]
                                            / theirs["particle_steps_per_s"], 2),
        "n": args.n,
        "mean_centroid_height_m": [ours["mean_centroid_height_m"],
                                   theirs["mean_centroid_height_m"]],
        "floor_load_over_weight": [ours["floor_load_over_weight"],
                                   theirs["floor_load_over_weight"]],
        "boundary_load_over_weight": [ours["boundary_load_over_weight"],
                                      theirs["boundary_load_over_weight"]],
        "potential_energy_J": [ours["potential_energy_J"], theirs["potential_energy_J"]],
        "max_overlap_over_volume": [ours["max_overlap_over_volume"],
                                    theirs["max_overlap_over_volume"]],
        "max_piece_inside_fraction": [ours["max_piece_inside_fraction"],
                                      theirs["max_piece_inside_fraction"]],
        "layer_gap_m": args.layer_gap,
        "pack_depth_m": args.pack_depth,
        "yade_version": theirs.get("yade_version"),
    }


def main(argv=None):
    ap = _parser()
    args = ap.parse_args(argv)
    _check_args(ap, args)
    exe = shutil.which(args.yade)
    if exe is None:
        sys.stderr.write(
            f"yade_compare: YADE executable {args.yade!r} not found. YADE is not a dependency "
            f"of this project; install it separately (Debian/Ubuntu: apt-get install yade) or "
            f"pass --yade PATH.\n")
        return 2
    sim = dense_pack.build(args.n, True, args.seed, layer_gap=args.layer_gap,
                           pack_depth=args.pack_depth)
    scene = scene_description(sim)
    if args.yade_verlet_dist is not None:
        scene["skin"] = float(args.yade_verlet_dist)
    n_settle = int(round(args.settle / sim.dt))
    n_avg = max(int(round(args.avg / sim.dt)), 1)
    key = {"n": args.n, "seed": args.seed, "layer_gap": args.layer_gap,
           "pack_depth": args.pack_depth,
           "yade_verlet_dist": scene["skin"], "settle_steps": n_settle, "steps": args.steps,
           "avg_steps": n_avg, "yade_damping": args.yade_damping}
    workdir, tmp = _workdir(args, key)
    try:
        ours_file = os.path.join(workdir, "ours.json")
        if os.path.exists(ours_file):        # a continued run: ours is already measured
            with open(ours_file) as f:
                ours = json.load(f)
        else:
            ours = run_ours(sim, n_settle, args.steps, n_avg)
            with open(ours_file, "w") as f:
                json.dump(ours, f)
        print(json.dumps(ours), flush=True)
        theirs = run_yade(exe, scene, workdir, n_settle, args.steps, n_avg, args.yade_damping,
                          args.yade_max_wall, args.yade_timeout)
    finally:
        if tmp is not None:
            tmp.cleanup()
    print(json.dumps(theirs), flush=True)
    if theirs.get("status") == "partial":
        sys.stderr.write(f"yade_compare: YADE settled {theirs['iter']} of {n_settle} steps; "
                         f"rerun the same command to continue\n")
        return 3
    if not tmp and os.path.exists(ours_file):   # done: the next run measures both afresh
        os.remove(ours_file)
    print(json.dumps(_comparison(args, ours, theirs)))
    if not theirs["pass_through_ok"] or not ours["pass_through_ok"]:
        bad = [c["code"] for c in (ours, theirs) if not c["pass_through_ok"]]
        sys.stderr.write(f"yade_compare: pass-through check failed for {', '.join(bad)}: a "
                         f"piece is more than {PASS_THROUGH_LIMIT:.0%} inside others "
                         f"(max_piece_inside_fraction)\n")
        return 4
    return 0


if __name__ == "__main__":
    sys.exit(main())
