"""Long variants of the hard cases (issue 15 §2; the fast ones are
tests/dem_core/engine/test_hard_cases.py).

Each case prints one line: case, outcome (ok / refused: CAUSE / FAIL: WHY) and its key figures.
Exits 1 if any case FAILs (non-finite state, energy gained beyond the bound, wrong sign, an
error that does not name its cause). A refusal that names its cause is an accepted outcome.

Cases:
- overlap_pairs: random pairs of Table 10 polygon pieces, random orientations, created
  overlapping by 5-50 % of the smaller volume (Table 8 ice, free fall): they separate, and the
  kinetic energy released stays below F0 d (the initial elastic force Y V0 / Lc times the
  translation along its normal that separates them, >= the elastic energy for a force that
  falls as the overlap shrinks); one at 60 % must be refused as a deep overlap.
- overlap_pile: a grid of pieces spaced so that neighbours overlap, floating in water: the
  pile comes apart (overlap fractions near zero), finite, no speed beyond the guard.
- steel_stiff_ice: a 5 GPa ice block on a steel plate for 0.1 s (~50 000 steps): weight
  carried to 1e-9, sink m g Lc / (Y A) to 1e-6.
- tiny_loaded_column: the same 300 pieces in a 2 m box, seven layers stacked in columns, dry:
  a tail piece (1/8 of the median volume) under five pieces is pressed beyond half its volume
  with Table 8 ice (the contact law's static overlap V = F Lc / Y: about 40 % at rest); the
  run must either hold or be refused naming the deep overlap.
- tiny_and_slivers: a 3.2 m box with three layers of 300 generated pieces (beta tails
  included) and 20 1:50 slivers on top, dropped onto a floor inside four walls (1 s):
  finite, energy never above the start, and over a further 0.1 s the planes' impulse equals
  weight x time + the change of vertical momentum (1e-6); dt and whether the sliver warning
  fires.
- waterline: 40 pieces at random orientations, each with its lowest vertex exactly on the
  waterline, with drag for 8 s: each floats, its buoyancy averaged over the last 2 s equal to
  its weight (ρ_w V_sub = m) to 0.5 %.
- ramming_2ms: the small ship scene at 2 m/s through the ridge (run_ship, monolithic, 1 s):
  finite, the ridge resists (mean ridge_fx < 0), overlaps below the guard.
- ship_stops: the small ship scene without propeller, bow 8 cm in the rubble at 0.12 m/s
  (2.5 s): the ship stops in the ridge, finite, its surge speed never grows, the level ice
  always opposes the motion, not pushed astern beyond 1 % of v0, and at rest the ridge's
  push astern balances the level ice (5 %). (Without level ice the small ridge alone resists with about 1 N: 0.1 m/s falls to
  0.097 m/s in 3 s; stopping on the ridge force alone is beyond a short run.)

Usage: ``NUMBA_NUM_THREADS=1 python benchmarks/hard_cases.py [--only overlap_pairs,...]``
"""
from __future__ import annotations

import argparse
import math
import sys
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dem_core import generate_rubble, overlap  # noqa: E402
from dem_core.engine.errors import SimulationError  # noqa: E402
from dem_core.engine.simulation import Simulation, SimulationParameters  # noqa: E402
from dem_core.engine.quaternion import quaternion_to_matrix  # noqa: E402
from dem_core.engine.world import WorldBuilder  # noqa: E402

YOUNG = 9.09e4   # Table 8
RHO = 900.0
G = 9.81


class Fail(Exception):
    pass


def check(condition, why):
    if not condition:
        raise Fail(why)


def box(a, b, c):
    return np.array([[x, y, z] for x in (-a / 2, a / 2) for y in (-b / 2, b / 2)
                     for z in (-c / 2, c / 2)])


def finite(world):
    return all(np.all(np.isfinite(a)) for a in (world.position, world.velocity,
                                                 world.quaternion, world.omega_body))


def random_quaternion(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


# --------------------------------------------------------------------------- cases
def case_overlap_pairs():
    rng = np.random.default_rng(7)
    pieces = generate_rubble(80, 0.0415, seed=7).pieces
    worst, n_ok = 0.0, 0
    for k in range(40):
        va, vb = pieces[2 * k].vertices, pieces[2 * k + 1].vertices
        qa, qb = random_quaternion(rng), random_quaternion(rng)
        ra, rb = quaternion_to_matrix(qa), quaternion_to_matrix(qb)
        wa, wb_ = va @ ra.T, vb @ rb.T
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        smaller = min(pieces[2 * k].volume, pieces[2 * k + 1].volume)
        target = rng.uniform(0.05, 0.5)
        lo, hi = 0.0, 0.5  # distance of b's centroid from a's along u: lo overlaps deeply
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if overlap(wa, wb_ + mid * u).volume / smaller > target:
                lo = mid
            else:
                hi = mid
        at = lo
        first = overlap(wa, wb_ + at * u)
        n = first.normal
        # translation along the force normal that separates them
        lo, hi = 0.0, 0.5
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if overlap(wa, wb_ + at * u + mid * n).volume > 0:
                lo = mid
            else:
                hi = mid
        wb = WorldBuilder()
        wb.add_body(va, position=(0, 0, 0), orientation=qa, density=RHO, young_modulus=YOUNG,
                    friction=0.5)
        wb.add_body(vb, position=tuple(at * u), orientation=qb, density=RHO,
                    young_modulus=YOUNG, friction=0.5)
        world = wb.build()
        r = world.lc_radius
        lc = 4.0 * r[0] * r[1] / (r[0] + r[1])
        bound = YOUNG * first.volume / lc * hi
        sim = Simulation(world, SimulationParameters(), effects=("gravity", "damping", "friction"))
        e0 = sim.kinetic_energy() + sim.potential_energy()["gravity"]
        steps = 0
        while steps == 0 or np.any(sim.pair_volume > 0):
            sim.step(10)
            steps += 10
            check(finite(world), f"pair {k}: non-finite state")
            check(steps < 20000, f"pair {k}: still overlapping after {steps} steps")
        released = sim.kinetic_energy() + sim.potential_energy()["gravity"] - e0
        check(released <= bound, f"pair {k}: released {released:.4g} J > F0 d {bound:.4g} J")
        worst = max(worst, released / bound)
        n_ok += 1
    # beyond half: refused
    wb = WorldBuilder()
    for x in (0.0, 0.04):
        wb.add_body(box(0.1, 0.1, 0.02), position=(x, 0, 0), density=RHO, young_modulus=YOUNG,
                    friction=0.5)
    try:
        Simulation(wb.build(), SimulationParameters(), effects=("gravity",)).step(1)
        raise Fail("60 % overlap was not refused")
    except SimulationError as exc:
        check("deep overlap" in str(exc), f"60 % overlap refused without the cause: {exc}")
    return f"{n_ok} pairs separated, max released / (F0 d) = {worst:.3f}; 60 % refused (deep overlap)"


def case_overlap_pile():
    rubble = generate_rubble(144, 0.0415, seed=9)
    spacing = 0.09  # pieces ~8 cm wide, up to 15 cm: neighbours overlap
    idx = np.arange(144)
    pos = np.column_stack([(idx % 12) * spacing, (idx // 12) * spacing, np.full(144, -0.01)])
    rng = np.random.default_rng(9)
    wb = WorldBuilder()
    wb.add_rubble(rubble, pos, density=RHO, young_modulus=YOUNG, friction=0.5,
                  orientations=np.array([[math.cos(a / 2), 0, 0, math.sin(a / 2)]
                                         for a in rng.uniform(0, 2 * math.pi, 144)]))
    world = wb.build()
    sim = Simulation(world, SimulationParameters(),
                     effects=("gravity", "buoyancy", "drag", "damping", "friction"))
    try:
        sim.step(1)
    except SimulationError as exc:
        check("deep overlap" in str(exc), f"refused without the cause: {exc}")
        return f"refused: {exc}"
    first = float(np.max(_overlap_fractions(sim)))
    peak = 0.0
    for _ in range(int(0.5 / sim.dt) // 50):
        sim.step(50)
        peak = max(peak, float(np.max(np.linalg.norm(world.velocity, axis=1))))
        check(finite(world), "non-finite state")
    last = float(np.max(_overlap_fractions(sim)))
    check(last < 0.05, f"still overlapping {last:.3f} after 0.5 s")
    return (f"{world.dynamic_bodies.size} pieces, max overlap {first:.2f} -> {last:.4f} of a "
            f"volume in 0.5 s, peak speed {peak:.3f} m/s (guard {sim.speed_limit():.0f} m/s)")


def _overlap_fractions(sim):
    w = sim.world
    total = np.zeros(w.n_bodies)
    np.add.at(total, sim.pair_a, sim.pair_volume)
    np.add.at(total, sim.pair_b, sim.pair_volume)
    return total[w.dynamic_bodies] / w.volume[w.dynamic_bodies]


def case_steel_stiff_ice():
    young, size = 5e9, (0.1, 0.1, 0.02)
    wb = WorldBuilder()
    wb.add_body(box(*size), position=(0, 0, 0.01), density=RHO, young_modulus=young,
                friction=0.5)
    s = wb.add_structure([box(0.4, 0.4, 0.05)], position=(0, 0, -0.025), young_modulus=200e9,
                         friction=0.2)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(normal_damping=2.0, tangential_damping=1.0),
                     effects=("gravity", "damping", "friction", "ridge_contact"))
    n = int(0.1 / sim.dt)
    sim.step(n)
    check(finite(world), "non-finite state")
    mass, area = RHO * np.prod(size), size[0] * size[1]
    r = world.lc_radius
    lc = 4 * r[0] * r[1] / (r[0] + r[1])
    fz = sim.structure_wrench(s)[0][2]
    check(abs(fz / (-mass * G) - 1) < 1e-9, f"plate carries {fz:.6g} N, weight {mass * G:.6g} N")
    sink = mass * G * lc / (young * area)
    got = 0.01 - world.position[0, 2]
    check(abs(got / sink - 1) < 1e-6, f"sink {got:.4g} m, expected {sink:.4g} m")
    return f"{n} steps of dt {sim.dt:.3g} s, weight carried to {abs(fz / (mass * G) + 1):.1e}, sink {got:.3g} m"


def case_tiny_and_slivers(side=3.2):
    rubble = generate_rubble(300, 0.0415, seed=13)
    spacing = float(np.max(np.hypot(rubble.aabb[:, 0], rubble.aabb[:, 1]))) + 0.005
    per_row = int(side / spacing) - 1
    wb = WorldBuilder()
    k = 0
    for i, piece in enumerate(rubble.pieces):
        layer, cell = divmod(i, per_row * per_row)
        x = (cell % per_row - per_row / 2 + 0.5) * spacing
        y = (cell // per_row - per_row / 2 + 0.5) * spacing
        wb.add_body(piece.vertices, position=(x, y, 0.03 + layer * 0.05), density=RHO,
                    young_modulus=YOUNG, friction=0.5)
        k += 1
    top = 0.03 + (layer + 1) * 0.05
    for j in range(20):  # 1:50 needles and plates on top, a layer of their own
        shape = box(0.1, 0.002, 0.002) if j % 2 else box(0.1, 0.1, 0.002)
        wb.add_body(shape, position=((j % 5 - 2) * 0.3, (j // 5 - 1.5) * 0.3, top),
                    density=RHO, young_modulus=YOUNG, friction=0.5)
    wb.add_plane(normal=(0, 0, 1), point=(0, 0, 0), young_modulus=YOUNG, friction=0.5)
    for nx, ny in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        wb.add_plane(normal=(nx, ny, 0), point=(-nx * side / 2, -ny * side / 2, 0),
                     young_modulus=YOUNG, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(normal_damping=2.0, tangential_damping=1.0),
                     effects=("gravity", "damping", "friction"))
    if side < 3.0:  # seven layers in columns: may be refused, naming the cause
        try:
            sim.step(int(1.0 / sim.dt))
        except SimulationError as exc:
            check("deep overlap" in str(exc), f"refused without the cause: {exc}")
            b = int(str(exc).split()[1])
            return (f"refused: {exc}; that piece is {world.volume[b] / np.median(world.volume):.2f}"
                    f" x the median volume")
        check(finite(world), "non-finite state")
        return "a dry 7-layer column on tiny pieces held"
    from dem_core.ridge.builder import warn_sliver
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warn_sliver(sim)
    e0 = sim.kinetic_energy() + sim.potential_energy()["gravity"]
    worst = -np.inf
    for _ in range(int(1.0 / sim.dt) // 100):
        sim.step(100)
        worst = max(worst, sim.kinetic_energy() + sim.potential_energy()["gravity"] - e0)
        check(finite(world), "non-finite state")
    d = world.dynamic_bodies
    mass = 1.0 / world.inverse_mass[d]
    weight = G * float(np.sum(mass))
    check(worst <= 1e-9 * abs(e0), f"energy gained {worst:.3g} J")
    # vertical momentum over a further 0.1 s: the planes' impulse (trapezoid, as the velocity
    # update) = weight x time + the change of momentum; pair forces cancel exactly
    p0, impulse = float(np.sum(mass * world.velocity[d, 2])), 0.0
    before = -float(np.sum(sim.plane_reactions()[:, 2]))
    n = int(0.1 / sim.dt)
    for _ in range(n):
        sim.step(1)
        now = -float(np.sum(sim.plane_reactions()[:, 2]))
        impulse += 0.5 * sim.dt * (before + now)
        before = now
    dp = float(np.sum(mass * world.velocity[d, 2])) - p0
    balance = impulse - (weight * n * sim.dt + dp)
    check(abs(balance) < 1e-6 * weight * n * sim.dt, f"momentum balance off by {balance:.3g} N s")
    warned = f"sliver warning: {caught[0].message}" if caught else "no sliver warning"
    return (f"{d.size} bodies, dt {sim.dt:.3g} s, 1.1 s: energy gain {worst:.2e} J, planes "
            f"carry {now / weight:.4f} of the weight, vertical momentum balance "
            f"{abs(balance) / (weight * n * sim.dt):.1e}; {warned}")


def case_waterline():
    rng = np.random.default_rng(21)
    rubble = generate_rubble(40, 0.0415, seed=21)
    wb = WorldBuilder()
    for i, piece in enumerate(rubble.pieces):
        q = random_quaternion(rng)
        low = float((piece.vertices @ quaternion_to_matrix(q).T)[:, 2].min())
        wb.add_body(piece.vertices, position=((i % 8) * 0.15, (i // 8) * 0.15, -low),
                    orientation=q, density=RHO, young_modulus=YOUNG, friction=0.5)
    world = wb.build()
    sim = Simulation(world, SimulationParameters(), effects=("gravity", "buoyancy", "drag"))
    sim.step(int(6.0 / sim.dt))
    d = world.dynamic_bodies
    samples = []
    for _ in range(int(2.0 / sim.dt) // 10):  # the last 2 s, about 5 heave periods
        sim.step(10)
        check(finite(world), "non-finite state")
        sim.potential_energy()
        samples.append(1000.0 * sim.sub_volume[d] * world.inverse_mass[d])
    samples = np.array(samples)
    mean = samples.mean(axis=0)
    # still bobbing (quadratic drag decays slowly); the mean net force over the window is
    # m dv/T, below 0.5 % of the weight for |dv| < 0.05 m/s
    check(np.all(np.abs(mean - 1) < 5e-3), f"mean ρ_w V_sub / m from {mean.min():.5f} to "
                                             f"{mean.max():.5f}")
    return (f"{d.size} pieces from the waterline, 6-8 s: mean ρ_w V_sub / m in "
            f"[{mean.min():.5f}, {mean.max():.5f}] (instantaneous {samples[-1].min():.3f}-"
            f"{samples[-1].max():.3f})")


def _ship_scene(**ship):
    from dem_core.config.scene import parse_scene
    path = ROOT / "scenes" / "ship_small.toml"
    data = tomllib.loads(path.read_text())
    drop = ship.pop("drop", ())
    data["scene"]["effects"] = [e for e in data["scene"]["effects"] if e not in drop]
    data["ship"].update(ship)
    return parse_scene(data, base_dir=path.parent, source=path)


def case_ramming_2ms():
    from ridge_cosim.ship_run import run_ship
    scene = _ship_scene(initial_velocity=[2.0, 0.0, 0.0])
    run = run_ship(scene, ROOT / "scenes" / "ridges" / "ship_small.npz", mode="monolithic",
                   max_time=1.0)
    c = run.columns
    check(all(np.all(np.isfinite(c[k])) for k in c), "non-finite output")
    touching = c["ridge_fx"] != 0.0  # the hull in contact with rubble
    mean_fx = float(np.mean(c["ridge_fx"][touching])) if touching.any() else 0.0
    check(mean_fx < 0.0, f"mean ridge_fx {mean_fx:.4g} N while in contact")
    check(float(np.max(c["max_overlap_fraction"])) < 0.5, "overlap beyond the guard")
    return (f"1 s at 2 m/s: x {c['x'][0]:.2f} -> {c['x'][-1]:.2f} m, vx {c['vx'][-1]:.3f} m/s, "
            f"mean ridge_fx {mean_fx:.1f} N, max overlap {np.max(c['max_overlap_fraction']):.3f}")


def case_ship_stops():
    from ridge_cosim.ship_run import run_ship
    scene = _ship_scene(initial_velocity=[0.12, 0.0, 0.0], initial_position=[-2.22, 0.6, -0.12],
                        drop=("propeller",))
    run = run_ship(scene, ROOT / "scenes" / "ridges" / "ship_small.npz", mode="monolithic",
                   max_time=2.5)
    c = run.columns
    check(all(np.all(np.isfinite(c[k])) for k in c), "non-finite output")
    v0 = c["vx"][0]
    check(np.all(np.abs(c["vx"]) <= v0 * (1 + 1e-9)), f"surge speed grew to {np.abs(c['vx']).max():.4g} m/s")
    check(np.min(c["vx"]) > -0.01 * v0, f"pushed astern at {np.min(c['vx']):.3g} m/s")
    check(np.all(c["level_ice_fx"] * c["vx"] <= 0.0), "level ice not opposing the motion")
    check(np.mean(c["ridge_fx"]) < 0.0, "the ridge pushes ahead")
    check(abs(c["vx"][-1]) < 0.01 * v0, f"not stopped: vx {c['vx'][-1]:.4g} m/s")
    stop = c["time"][np.argmax(np.abs(c["vx"]) < 0.01 * v0)]
    # at rest the ridge's push astern is held by the level ice (its regularised v -> 0 branch)
    late = c["time"] > c["time"][-1] - 0.3
    ridge, ice = np.mean(c["ridge_fx"][late]), np.mean(c["level_ice_fx"][late])
    check(ridge < 0.0 and abs(ridge + ice) < 0.05 * abs(ridge),
          f"no surge balance at rest: ridge {ridge:.3g} N, level ice {ice:.3g} N")
    return (f"0.12 m/s, no thrust, bow 8 cm in the rubble: below 1 % of v0 at {stop:.2f} s "
            f"after {c['x'][-1] - c['x'][0]:.3f} m, vx {c['vx'][-1]:.1e} m/s at "
            f"{c['time'][-1]:.1f} s; at rest ridge_fx {ridge:.3f} N held by level ice "
            f"{ice:.3f} N")


CASES = {
    "overlap_pairs": case_overlap_pairs,
    "overlap_pile": case_overlap_pile,
    "steel_stiff_ice": case_steel_stiff_ice,
    "tiny_and_slivers": case_tiny_and_slivers,
    "tiny_loaded_column": lambda: case_tiny_and_slivers(side=2.0),
    "waterline": case_waterline,
    "ramming_2ms": case_ramming_2ms,
    "ship_stops": case_ship_stops,
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", default="", help="comma-separated case names")
    args = parser.parse_args(argv)
    names = [n for n in args.only.split(",") if n] or list(CASES)
    failed = 0
    for name in names:
        t0 = time.perf_counter()
        try:
            text = CASES[name]()
            outcome = text if text.startswith("refused") else "ok: " + text
        except Fail as exc:
            outcome, failed = f"FAIL: {exc}", failed + 1
        except SimulationError as exc:
            outcome, failed = f"FAIL (unexpected refusal): {exc}", failed + 1
        print(f"{name:18s} {outcome}  [{time.perf_counter() - t0:.1f} s]", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
