"""What looking at a ship run costs (issue 31 part 2): the same monolithic ship run with nothing,
and with ``--vtk``, ``--views`` and ``--animation`` at their defaults (a frame every
output.vtk_every or 1000 DEM steps; the views at the minimum speed and at the end), run one
after the other in fresh processes; prints the wall time of each run, the part spent on the
frames and views (the run's own count: reading the state, writing the VTK frames, drawing), the
overhead, the frame count and the file sizes, and whether the two CSVs are byte-identical (the
views only read the run's state). Then where the ridge pushes (issue 31 part 3): the run
with nothing, with ``--loads`` (per-part and per-region columns) and with ``--maps`` (also the
pressure and cover maps), each ``--repeat`` times alternating, the run's own wall time (its
"N s wall" line) and the ratio to the plain run (target <= 1.05), and whether the totals
columns of the --loads CSV are the plain CSV's; and, less exposed to the load of shared
cores, the same in one process: two ridge elements (accounting off and on, the on one also
sampling the maps at their default, every 0.01 s) stepped along the same hull path in
alternating blocks of DEM steps, the ratio of their summed step times; and likewise for the
views: two monolithic systems in one process, alternating blocks, the second observed by the
recorder of ``--vtk --views --animation`` (its set-up and drawing counted to it).

Usage: ``python benchmarks/ship_views.py [--scene scenes/ship_small.toml] [--max-time 2]
[--animation OUT.gif|OUT.mp4] [--keep DIR] [--repeat 2]``
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def _run(args: list[str]) -> tuple[float, str]:
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "ridge_cli", "ship", *args],
                          capture_output=True, text=True, cwd=REPO_ROOT)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"ridge ship {' '.join(args)} failed:\n{proc.stderr}")
    return wall, proc.stderr


def _size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", type=Path, default=REPO_ROOT / "scenes" / "ship_small.toml")
    parser.add_argument("--max-time", type=float, default=2.0)
    parser.add_argument("--animation", default="bottom.gif",
                        help="animation file name (.gif or .mp4)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the outputs in DIR")
    parser.add_argument("--repeat", type=int, default=2,
                        help="runs of each kind for the --loads/--maps timing (default 2)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="ship_views_") as work:
        out = args.keep or Path(work)
        out.mkdir(parents=True, exist_ok=True)
        common = [str(args.scene.resolve()), "--max-time", str(args.max_time)]
        off_wall, _ = _run(common + ["-o", str(out / "off.csv"), "-q"])
        on_wall, err = _run(common + ["-o", str(out / "on.csv"), "--vtk", str(out / "vtk"),
                                      "--views", str(out / "views"), "--animation",
                                      str(out / args.animation)])
        line = next((row for row in err.splitlines() if row.startswith("views:")), "")
        drawn = float(line.rsplit("drawn in ", 1)[1].split(" s")[0]) if "drawn in" in line \
            else float("nan")
        same = (out / "off.csv").read_bytes() == (out / "on.csv").read_bytes()
        print(f"scene {args.scene.name}, {args.max_time:g} s simulated, "
              f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'default')}")
        print(f"  off: {off_wall:.1f} s wall")
        print(f"  on:  {on_wall:.1f} s wall ({line})")
        print(f"  frames and views inside the run: {drawn:.1f} s = "
              f"{100 * drawn / on_wall:.1f} % of its wall time; process difference "
              f"{on_wall - off_wall:+.1f} s ({100 * (on_wall - off_wall) / off_wall:+.1f} %)")
        print(f"  sizes: vtk {_size(out / 'vtk') / 1e6:.1f} MB, views "
              f"{_size(out / 'views') / 1e6:.2f} MB, animation "
              f"{_size(out / args.animation) / 1e6:.2f} MB")
        print(f"  CSV byte-identical with and without: {same}")
        same_inprocess = _views_inprocess_timing(args.scene, args.max_time, out / "inproc",
                                                 args.animation)
        same_totals = _loads_timing(common, out, args.repeat)
        return 0 if same and same_totals and same_inprocess else 1


def _views_inprocess_timing(scene_path: Path, max_time: float, out: Path, animation: str,
                            block: int = 200) -> bool:
    """Views off vs on in one process: two monolithic systems of the same scene stepped in
    alternating blocks of DEM steps, the second observed by a recorder of --vtk, --views and
    --animation at their defaults (as ridge_cosim.ship_run._run_monolithic does), its set-up and its
    drawing at the end counted to it; prints the ratios of the two in CPU time of this process
    (time.process_time: the other jobs on shared cores change it least) and in wall time, and
    whether the ship states are the same bits."""
    from ridge_cosim.ship_run import _VIEW_STATE, _default_frame_steps, _recorder
    from ridge_cosim.ship_system import monolithic_system
    from ridge_cosim.ship_views import ViewOptions
    from dem_core.io.ridgefile import load_ridge
    from dem_core.config.scene import load_scene
    from fmu_ridge.ridge_element import RidgeForceElement
    from ridge_cli.cmd_ship import shipped_ridge
    scene = load_scene(scene_path)
    ridge = load_ridge(shipped_ridge(scene))
    systems, spent, cpu = [], [0.0, 0.0], [0.0, 0.0]
    for on in (0, 1):
        element = RidgeForceElement.from_scene(scene, ridge)
        system = monolithic_system(scene, element)
        system.initialize(0.0)
        systems.append((system, element))
    system, element = systems[1]
    t0, c0 = time.perf_counter(), time.process_time()
    views = ViewOptions(vtk_dir=out / "vtk", views_dir=out / "views", animation=out / animation)
    views.check(max_time)
    recorder = _recorder(views, scene, element, _default_frame_steps(scene))
    world = element.sim.world

    def state():
        return {name: getattr(world, name) for name in _VIEW_STATE}
    every = max(1, int(scene.output.csv_every))
    total = int(max_time / system.h + 1e-9)
    recorder.observe(0, system.time, system.components["ship"]["state.vx"], True, False, state)
    spent[1] += time.perf_counter() - t0
    cpu[1] += time.process_time() - c0
    for start in range(0, total, block):
        for i, (system, _) in enumerate(systems):
            t0, c0 = time.perf_counter(), time.process_time()
            for k in range(start + 1, min(start + block, total) + 1):
                system.do_step(record=False)
                if i:
                    recorder.observe(k, system.time, system.components["ship"]["state.vx"],
                                     k % every == 0 or k == total, k == total, state)
            spent[i] += time.perf_counter() - t0
            cpu[i] += time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    info = recorder.write()
    spent[1] += time.perf_counter() - t0
    cpu[1] += time.process_time() - c0
    a, b = (s.components["ship"] for s, _ in systems)
    same = all(a[name] == b[name] for name in ("state.x", "state.vx", "state.z", "state.pitch"))
    print(f"  in one process, {total} DEM steps in blocks of {block}, views off / on "
          f"({info['frames']} frames, {len(info.get('views', []))} views, animation): CPU "
          f"{cpu[0]:.2f} / {cpu[1]:.2f} s, ratio {cpu[1] / cpu[0]:.3f}; wall {spent[0]:.2f} / "
          f"{spent[1]:.2f} s, ratio {spent[1] / spent[0]:.3f} (target <= 1.05; the recorder's "
          f"own wall count {info['wall_s']:.2f} s: VTK {info['vtk_s']:.2f} s, views "
          f"{info['views_s']:.2f} s, animation {info.get('animation_s', 0.0):.2f} s); the same "
          f"ship state bit for bit: {same}")
    return same


def _run_wall(stderr: str) -> float:
    """The run's own wall time from its summary line ('...; 12.3 s wall')."""
    line = next(row for row in stderr.splitlines() if row.rstrip().endswith(" s wall"))
    return float(line.rsplit(";", 1)[1].split()[0])


def _loads_timing(common: list[str], out: Path, repeat: int) -> bool:
    """Where the ridge pushes: plain, --loads and --maps runs, alternating (module docstring)."""
    from ridge_cosim.ship_run import CSV_COLUMNS, read_ship_csv
    walls = {"plain": [], "loads": [], "maps": []}
    for k in range(max(1, repeat)):
        for kind, extra in (("plain", []), ("loads", ["--loads"]),
                            ("maps", ["--maps", str(out / f"maps_{k}")])):
            _, err = _run(common + ["-o", str(out / f"{kind}.csv")] + extra)
            walls[kind].append(_run_wall(err))
    best = {kind: min(values) for kind, values in walls.items()}
    print("  where the ridge pushes (best of "
          f"{max(1, repeat)}, the run's own wall time): plain {best['plain']:.2f} s, --loads "
          f"{best['loads']:.2f} s (ratio {best['loads'] / best['plain']:.3f}), --maps "
          f"{best['maps']:.2f} s (ratio {best['maps'] / best['plain']:.3f}); target <= 1.05")
    plain, loads = read_ship_csv(out / "plain.csv"), read_ship_csv(out / "loads.csv")
    same = all((plain[c] == loads[c]).all() for c in CSV_COLUMNS)
    extra = len(loads) - len(CSV_COLUMNS)
    print(f"  --loads: {extra} more columns; the totals the plain run's: {same}")
    print(f"    all walls: " + "; ".join(f"{k} " + ", ".join(f"{w:.2f}" for w in v)
                                      for k, v in walls.items()))
    _inprocess_timing(Path(common[0]), float(common[2]))
    return same


def _inprocess_timing(scene_path: Path, max_time: float, block: int = 200) -> None:
    """Accounting off vs on (and the maps sampled) in one process (module docstring)."""
    from dem_core.io.ridgefile import load_ridge
    from dem_core.config.scene import load_scene
    from fmu_ridge.ridge_element import RidgeForceElement
    from ridge_cli.cmd_ship import shipped_ridge
    scene = load_scene(scene_path)
    ridge = load_ridge(shipped_ridge(scene))
    x0, y0, z0 = scene.ship.initial_position
    vx = scene.ship.initial_velocity[0]
    elements = []
    for maps in (0, 1):   # maps: the loads too, and the maps sampled by the element
        e = RidgeForceElement.from_scene(scene, ridge, maps=maps)
        e.prepare()
        for name, value in (("hull.x", x0), ("hull.y", y0), ("hull.z", z0), ("hull.vx", vx)):
            e[name] = value
        e.initialize(0.0)
        elements.append(e)
    dt = elements[0].dem_dt_max
    steps = int(max_time / dt)
    spent, cpu = [0.0, 0.0], [0.0, 0.0]
    for start in range(0, steps, block):
        for i, e in enumerate(elements):
            t0, c0 = time.perf_counter(), time.process_time()
            for k in range(start, min(start + block, steps)):
                e["hull.x"] = x0 + vx * (k + 1) * dt
                e.step(k * dt, dt)
            spent[i] += time.perf_counter() - t0
            cpu[i] += time.process_time() - c0
    same = elements[0]["force.fx"] == elements[1]["force.fx"]
    print(f"  in one process, {steps} DEM steps in blocks of {block}, off / on (loads + maps "
          f"sampled every {elements[1].maps_every} steps): CPU {cpu[0]:.2f} / {cpu[1]:.2f} s, "
          f"ratio {cpu[1] / cpu[0]:.3f}; wall {spent[0]:.2f} / {spent[1]:.2f} s, ratio "
          f"{spent[1] / spent[0]:.3f} (target <= 1.05); same ridge force: {same}")


if __name__ == "__main__":
    sys.exit(main())
