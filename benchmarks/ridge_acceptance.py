"""Ridge-creation acceptance for several seeds (moved out of the suite, which builds one seed).

    python benchmarks/ridge_acceptance.py [--seeds 1,2,3]

Builds the test suite's tiny ridge (tests/test_ridge_builder.py: ~90 box plates, Table 8
materials, 45-degree sides) for each seed and prints one line per seed: the keel depth and
porosity the builder reports, the same recomputed from the bodies (scipy rotations, trimesh
volumes), their targets, and whether both lie within 10 % of the target. Exit 1 when one does not.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def main(argv=None) -> int:
    import test_ridge_builder as t

    from dem_core.ridge_builder import build_ridge
    from dem_core.scene import load_scene

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default=",".join(map(str, t.ACCEPTANCE_SEEDS)))
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "tiny.toml"
        path.write_text(t.TINY_SCENE)
        scene = load_scene(path)
    r, failed = scene.ridge, 0
    for seed in (int(s) for s in args.seeds.split(",")):
        build = build_ridge(scene, seed=seed)
        st = build.stats
        mine = t.independent_profile(build.world, scene, st["d_max"])
        ok = (abs(mine["keel_depth"] - r.keel_height) <= 0.1 * r.keel_height
              and abs(mine["porosity"] - r.void_fraction) <= 0.1 * r.void_fraction)
        failed += not ok
        print(f"seed {seed}: keel depth {st['keel_depth']:.4f} m (recomputed "
              f"{mine['keel_depth']:.4f}, target {r.keel_height}), porosity {st['porosity']:.4f} "
              f"(recomputed {mine['porosity']:.4f}, target {r.void_fraction}), "
              f"{st['n_particles']} pieces: {'ok' if ok else 'OUTSIDE 10 %'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
