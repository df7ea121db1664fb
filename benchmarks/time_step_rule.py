"""What sets the DEM time step of a built ridge, and what a rule over the contacts that can occur
would give instead (issue 14 item 3: "a time step from the stiffest contact that can actually
occur in the next steps instead of the stiffest pair of any two pieces").

    python benchmarks/time_step_rule.py scenes/ship_ridge.toml --ridge scenes/ridges/ship_ridge.npz

Builds the scene's simulation with the structure ``--advance`` m into the rubble (as
benchmarks/full_scale.py does), takes one step to fill the Verlet pair list, and prints: the
rule's dt (stiffest possible contact: every body pair, plane and structure part), the two bodies
that set it and their masses against the median, and the dt of the stiffest pair in the pair
list (the pairs whose boxes are within the skin now) with quantiles over the list. The ratio of
the two is the most a pair-list rule could gain (the list changes as pieces move, so its minimum
drifts toward the global one).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv=None):
    from full_scale import _punch_simulation, _ship_simulation

    from dem_core.engine.contact_law import contact_length, contact_stiffness
    from dem_core.io.ridgefile import load_ridge
    import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
    from dem_core.config.scene import load_scene

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", type=Path)
    parser.add_argument("--ridge", type=Path, required=True)
    parser.add_argument("--advance", type=float, default=0.5, help="m into the rubble")
    args = parser.parse_args(argv)
    scene = load_scene(args.scene)
    make = _ship_simulation if scene.kind == "ship" else _punch_simulation
    sim = make(scene, load_ridge(args.ridge), args.advance)
    w, p, d = sim.world, sim.params, sim.world.dynamic_bodies
    slot = -np.ones(w.n_bodies, dtype=np.int64)
    slot[d] = np.arange(d.size)
    mass = 1.0 / w.inverse_mass[d]

    def ratio(i, j):  # m_red / k of dynamic slots i, j (the rule of stable_time_step)
        young = min(w.young[d[i]], w.young[d[j]])
        area = min(w.max_face_area[d[i]], w.max_face_area[d[j]])
        lc = contact_length(w.lc_radius[d[i]], w.lc_radius[d[j]], p.lc_factor, p.lc_fixed)
        return (mass[i] * mass[j] / (mass[i] + mass[j])
                / contact_stiffness(young, area, lc, p.tangential_stiffness_ratio))

    best = (math.inf, -1, -1)
    for i in np.argsort(mass)[:200]:     # the stiffest pair has a light member
        for j in range(d.size):
            if j != i and ratio(i, j) < best[0]:
                best = (ratio(i, j), int(i), int(j))
    sim.step(1)
    listed = [ratio(slot[a], slot[b]) for a, b in zip(sim.pair_a, sim.pair_b)
              if slot[a] >= 0 and slot[b] >= 0]
    dt_pairs = [p.frac * math.sqrt(q) for q in np.quantile(listed, [0.0, 0.001, 0.01, 0.5])]
    out = {
        "scene": scene.name, "bodies": int(d.size), "frac": p.frac,
        "dt_rule": sim.dt,
        "dt_stiffest_body_pair": p.frac * math.sqrt(best[0]),
        "stiffest_pair_masses_kg": [float(mass[best[1]]), float(mass[best[2]])],
        "median_mass_kg": float(np.median(mass)),
        "pair_list": len(listed),
        "dt_pair_list_min": dt_pairs[0],
        "dt_pair_list_quantiles_0.1%_1%_50%": dt_pairs[1:],
        "gain_pair_list_rule": dt_pairs[0] / sim.dt,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
