"""Where a creation loses the prescribed profile: the profile measured from the pieces' vertices
(:mod:`dem_core.ridge.measure`) at each phase change of one build (method mould: the pieces at
full size in the mould, the walls starting to withdraw, the walls off, at rest).

    python benchmarks/ridge_stages.py triangle 2 --length 3.137

PROFILE is one of benchmarks/ridge_acceptance.py's; ``--length`` m overrides the ridge length
(the triangle slice is 0.6 m, the full Table 10 ridge 3.137 m). One line per stage: the errors
in % of the keel depth, the widths under the ice and at 1/4, 1/2 and 3/4 depth, the porosity in
the envelope, and the RMS shape error (% of the keel height).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

KEYS = ("keel_depth", "width_ice_underside", "width_quarter_depth", "width_half_depth",
        "width_three_quarter_depth", "porosity_envelope")
LABELS = ("depth", "under ice", "1/4", "1/2", "3/4", "porosity")
#: the creation's phases (dem_core.ridge.creation) by the moment they start
STAGES = {"settle": "full size", "reversed": "reversal", "free": "walls off",
          "compaction": "planes on", "fill": "at width", "end": "end"}


def stages(scene, seed: int):
    """[(phase entered, simulated time s, measurement report)] of one creation of ``scene``."""
    from dem_core.ridge.builder import ridge_arrays
    from dem_core.ridge.creation import creation_done, creation_init, creation_step
    from dem_core.ridge.measure import measure_ridge
    creation, state = creation_init(scene, seed=seed)
    out, phase = [], state.phase
    while not creation_done(creation, state):
        creation_step(creation, state)
        if state.phase != phase or creation_done(creation, state):
            phase = state.phase if not creation_done(creation, state) else "end"
            arrays = ridge_arrays(creation.world, creation.sim)
            out.append((phase, creation.sim.time, measure_ridge(arrays, scene).report))
    return out


def main(argv=None) -> int:
    from ridge_acceptance import PROFILES, acceptance_scene
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("profile", choices=PROFILES)
    p.add_argument("seed", type=int)
    p.add_argument("--length", type=float, help="ridge length, m (default: the profile's)")
    a = p.parse_args(argv)
    scene = acceptance_scene(a.profile)
    if a.length is not None:
        if not a.length > 0.0:
            p.error(f"--length: must be > 0 m, got {a.length}")
        scene = dataclasses.replace(scene, ridge=dataclasses.replace(scene.ridge, length=a.length))
    t0 = time.perf_counter()
    rows = stages(scene, a.seed)
    print(f"{a.profile} seed {a.seed}, {scene.ridge.length:g} m long, "
          f"{time.perf_counter() - t0:.0f} s wall; errors in %:")
    print(f"{'stage entered':>14} {'t (s)':>6} " + " ".join(f"{lab:>9}" for lab in LABELS)
          + f" {'RMS':>5}")
    for phase, t, rep in rows:
        print(f"{STAGES.get(phase, phase):>14} {t:6.2f} "
              + " ".join(f"{rep[k]['error_pct']:+9.1f}" for k in KEYS)
              + f" {rep['rms_shape_error']['achieved']:5.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
