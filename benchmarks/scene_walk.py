"""The walk of a scene through a ship run (issue 30): which modules handle the Scene object,
in what order, and whether it ever climbs back up the layers.

    python benchmarks/scene_walk.py [--mode cosim] [--max-time 0.05]

Runs ``ridge ship scenes/ship_small.toml`` in this process under ``sys.setprofile`` and records
every Python call that receives the run's Scene (an argument, or ``self`` holding it as an
attribute), with the caller's module. Printed:
- stays: consecutive calls in one module merged, in order, with the module's layer
  (``ridge_cli -> ridge_studies -> ridge_cosim -> fmu_ridge -> models -> dem_core``);
- climbs: a call that hands the scene (as an argument) from a module to one in a higher layer
  (a callback or an import inside a function going up), each with caller and callee; calls up
  into an object that already holds the scene (the FMU runtime stepping its component) are
  listed apart: nothing is handed up;
- re-reads: how often a scene is parsed from TOML again (``parse_scene``) and
  written back to TOML (``scene_toml``) after the first load: the scene's round trips.
An FMU instantiated in this process (fmpy) runs its model code here too and is walked with it;
the FMU reads its scene from its resources, which counts as a re-read."""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

LAYERS = ("ridge_cli", "ridge_studies", "ridge_cosim", "fmu_ridge", "models", "dem_core")
READS = {"parse_scene"}
WRITES = {"scene_toml"}


def _layer(module: str) -> int | None:
    top = module.split(".")[0]
    return LAYERS.index(top) if top in LAYERS else None


def walk(argv: list[str]) -> dict:
    from dem_core.config.scene import Scene
    from ridge_cli.main import main as ridge_main
    calls, reads, writes = [], [], []

    def holds_scene(frame) -> str | None:
        """"argument" when the call is handed the scene, "held" when its object holds it."""
        code = frame.f_code
        held = None
        for name in code.co_varnames[:code.co_argcount + code.co_kwonlyargcount]:
            value = frame.f_locals.get(name)
            if isinstance(value, Scene):
                return None if name == "self" else "argument"  # Scene's own methods: not a stay
            if name == "self" and any(isinstance(v, Scene)
                                      for v in getattr(value, "__dict__", {}).values()):
                held = "held"
        return held

    def profile(frame, event, arg):
        if event != "call":
            return
        module = frame.f_globals.get("__name__", "")
        name = frame.f_code.co_name
        if _layer(module) is None:
            return
        if name in READS:
            reads.append(f"{module}.{name}")
        if name in WRITES:
            writes.append(f"{module}.{name}")
        how = holds_scene(frame)
        if how:
            caller = frame.f_back.f_globals.get("__name__", "") if frame.f_back else ""
            calls.append((caller, module, name, how))

    sys.setprofile(profile)
    try:
        status = ridge_main(argv)
    finally:
        sys.setprofile(None)
    return dict(status=status, calls=calls, reads=reads, writes=writes)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", default="cosim", choices=("monolithic", "cosim", "osp"))
    parser.add_argument("--max-time", default="0.05")
    parser.add_argument("--scene", default=str(Path(__file__).resolve().parents[1] / "scenes"
                                               / "ship_small.toml"))
    args = parser.parse_args(argv)
    out = Path(tempfile.mkdtemp(prefix="scene_walk_")) / "ship.csv"
    result = walk(["ship", args.scene, "--mode", args.mode, "--max-time", args.max_time,
                   "-o", str(out), "-q"])
    stays = []
    for caller, module, name, _ in result["calls"]:
        if stays and stays[-1][0] == module:
            stays[-1][1].add(name)
        else:
            stays.append((module, {name}))
    climbs = [(c, m, n) for c, m, n, how in result["calls"]
              if how == "argument" and _layer(c) is not None and _layer(m) < _layer(c)]
    driven = {(c, m, n) for c, m, n, how in result["calls"]
              if how == "held" and _layer(c) is not None and _layer(m) < _layer(c)}
    print(f"ridge ship {Path(args.scene).name} --mode {args.mode}: exit {result['status']}, "
          f"{len(result['calls'])} calls with the scene, {len(stays)} stays in "
          f"{len({m for m, _ in stays})} modules")
    for module, names in stays:
        print(f"  [{LAYERS[_layer(module)]:>13}] {module}: {', '.join(sorted(names))}")
    print(f"climbs (a call handing the scene up a layer): {len(climbs)}")
    for caller, module, name in climbs:
        print(f"  {caller} -> {module}.{name}")
    print(f"calls up a layer into an object that holds the scene (a runtime driving its "
          f"component; nothing handed up): {len(driven)} kinds")
    for caller, module, name in sorted(driven):
        print(f"  {caller} -> {module}.{name}")
    extra_reads = result["reads"][1:]
    print(f"scene parsed again after the first load: {len(extra_reads)} "
          f"{extra_reads}; written back to TOML: {len(result['writes'])} {result['writes']}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    raise SystemExit(main())
