"""Bit-identity and speed of the pair contact kernels between two versions of the engine.

    python benchmarks/pair_kernel.py dump OUT.npz [--n 300] [--steps 600] [--dry]
        [--sleep-speed 0.02] [--contact-reuse 0.05] [--track-structure]
    python benchmarks/pair_kernel.py compare A.npz B.npz
    python benchmarks/pair_kernel.py time [--n 300] [--steps 100] [--repeat 5] [--pairs 1000]
    python benchmarks/pair_kernel.py against BASE_TREE MINE_TREE [--n 300] [--calls 20]
        [--repeat 5] [--contact-reuse 0.05]

The engine imported is the first ``dem_core`` on sys.path: run the same command with
PYTHONPATH set to each version's tree (and a NUMBA_CACHE_DIR of its own) and compare.

dump: a dense pack (benchmarks/dense_pack.py: wet by default, --dry on the floor) of --n pieces
stepped --steps steps, then every ndarray reachable from the Simulation (its World, pair
arrays, planes, sleep state, ...; by attribute path) saved to OUT.npz. --track-structure
switches the structure contact accounting on (the pair kernels' contact rows; the pack has no
structure, so the rows stay unwritten and only the switch's path runs).
compare: every array of A against B with np.array_equal (bit for bit, NaN at the same places
equal); prints the count and the names of any that differ, exit status 1 if any does.
time: process CPU milliseconds per step of the "contacts" force term (pair_contact_kernel, or
pair_contact_reuse_kernel with --contact-reuse) over --repeat blocks of --steps steps of the
pack settled --settle s, and overlap_batch_kernel's CPU microseconds per pair on --pairs
rubble-like pairs (benchmarks/overlap_speed.py's mix, half the pairs just apart); one JSON
line with each block's figure, so that runs of two versions alternated in turn can be
compared by min and median.
against: both trees' pair kernel (pair_contact_reuse_kernel with --contact-reuse) and
overlap_batch_kernel loaded into one process (copies of their forces.py and overlap.py, see
load_engine_copy) and called on the same state, alternated ABBA, --repeat blocks of --calls
calls each (--tile: each call runs the active pair list that many times over); process CPU ms
per call (min, median), the ratio, the outputs compared bit for bit, and the CPU time of a
call with no pair (what a copy spends outside the pair loop, ~0.6 ms measured, more than the
package's whole call: it dilutes the ratio unless --tile outweighs it).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import numpy as np

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # one thread: the machine is shared

import dense_pack  # noqa: E402  (benchmarks/ is the script's folder, first on sys.path)


def make_sim(args):
    """The dense pack with the knobs of ``args`` (sleep_speed, contact_reuse)."""
    sim = dense_pack.build(args.n, args.dry, args.seed)
    if args.sleep_speed or args.contact_reuse:
        from dem_core.engine.simulation import Simulation
        params = dataclasses.replace(sim.params, sleep_speed=args.sleep_speed,
                                     contact_reuse=args.contact_reuse)
        sim = Simulation(sim.world, params, effects=sim.effects)
    return sim


def arrays_of(root, prefix="sim", depth=0, seen=None, out=None):
    """{attribute path: ndarray} of every array reachable from ``root`` through attributes,
    tuples, lists and dicts of the engine's own objects (dem_core classes), each object once."""
    seen = set() if seen is None else seen
    out = {} if out is None else out
    if id(root) in seen or depth > 6:
        return out
    seen.add(id(root))
    if isinstance(root, np.ndarray):
        if root.dtype != object:
            out[prefix] = root
        return out
    if isinstance(root, dict):
        items = [(str(k), v) for k, v in root.items()]
    elif isinstance(root, (tuple, list)):
        fields = getattr(root, "_fields", None)
        items = list(zip(fields, root)) if fields else [(str(i), v) for i, v in enumerate(root)]
    elif type(root).__module__.startswith("dem_core") and hasattr(root, "__dict__"):
        items = list(vars(root).items())
    else:
        return out
    for name, value in items:
        arrays_of(value, f"{prefix}.{name}", depth + 1, seen, out)
    return out


def cmd_dump(args):
    sim = make_sim(args)
    if args.track_structure:
        sim.track_structure_contacts()
    sim.step(args.steps)
    found = arrays_of(sim)
    np.savez(args.out, **found)
    print(json.dumps({"arrays": len(found), "steps": args.steps, "contacts": sim.contact_count,
                      "kinetic_energy_J": sim.kinetic_energy()}))
    return 0


def cmd_compare(args):
    a = np.load(args.a)
    b = np.load(args.b)
    names = sorted(set(a.files) | set(b.files))
    missing = [n for n in names if n not in a.files or n not in b.files]
    differ = [n for n in names if n not in missing
              and not (a[n].shape == b[n].shape and a[n].dtype == b[n].dtype
                       and np.array_equal(a[n], b[n], equal_nan=a[n].dtype.kind in "fc"))]
    equal = len(names) - len(missing) - len(differ)
    print(f"{equal} of {len(names)} arrays bit-identical; differ: {differ or 'none'}; "
          f"in one file only: {missing or 'none'}")
    return 1 if differ or missing else 0


def timed_contacts_term(sim):
    """Wrap the Simulation's "contacts" force term so that its process CPU time (s) adds up in
    the returned one-element list (CPU time, not wall: the machine is shared)."""
    terms = sim.force_terms() if callable(sim.force_terms) else sim.force_terms
    term = next(t for t in terms if t.name == "contacts")
    spent = [0.0]
    inner = term.apply

    def apply(ev):
        t0 = time.process_time()
        inner(ev)
        spent[0] += time.process_time() - t0
    term.apply = apply
    return spent


def overlap_cpu_us_per_pair(scene, calls):
    """Process CPU microseconds per pair of overlap_batch_kernel over ``calls`` calls on the
    overlap_speed scene (one thread, one scratch set), after a warm-up call."""
    from dem_core.engine.overlap import make_batch_scratch, overlap_batch_kernel
    geom, wv, wn, wd, pair_a, pair_b, _ = scene
    n = len(pair_a)
    args = (pair_a, pair_b, (wv, wn, wd, geom.face_offset, geom.loop_offset, geom.loop_vertex,
                             geom.vert_offset), make_batch_scratch(geom, 1),
            (np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)))
    overlap_batch_kernel(*args)
    t0 = time.process_time()
    for _ in range(calls):
        overlap_batch_kernel(*args)
    return 1e6 * (time.process_time() - t0) / (calls * n)


def cmd_time(args):
    import numba as nb

    import overlap_speed
    sim = make_sim(args)
    sim.step(2)                                   # compile / load
    sim.step(int(args.settle / sim.dt))
    spent = timed_contacts_term(sim)
    per_step = []
    for _ in range(args.repeat):
        spent[0] = 0.0
        sim.step(args.steps)
        per_step.append(spent[0] / args.steps)
    scene = overlap_speed.build_scene(args.pairs, apart_fraction=0.5)
    us_per_pair = [overlap_cpu_us_per_pair(scene, 5) for _ in range(args.repeat)]
    print(json.dumps({"threads": nb.get_num_threads(), "contacts": sim.contact_count,
                      "pairs": int(sim.pair_a.size),
                      "contacts_cpu_ms_per_step": [round(1e3 * t, 4) for t in per_step],
                      "overlap_cpu_us_per_pair": [round(t, 4) for t in us_per_pair]}))
    return 0


def load_engine_copy(tree, folder, prefix):
    """(overlap, forces) modules of the engine at ``tree`` (its dem_core/engine/overlap.py and
    forces.py, forces importing that copy's overlap; the other engine modules are this
    process's), written to ``folder`` and imported as <prefix>_overlap and <prefix>_forces, so
    that two versions' kernels run in one process. Both versions compared are loaded this way:
    a copy's kernels ran slower than the package's own (an identical copy up to 6x on the
    reuse kernel, measured), so the package itself is never one of the two."""
    import importlib.util
    from pathlib import Path
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    modules = []
    for name in ("overlap", "forces"):
        text = (Path(tree) / "dem_core" / "engine" / f"{name}.py").read_text(encoding="utf-8")
        text = text.replace("from dem_core.engine.overlap import",
                            f"from {prefix}_overlap import")
        path = folder / f"{prefix}_{name}.py"
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
        spec = importlib.util.spec_from_file_location(f"{prefix}_{name}", path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        modules.append(module)
    return modules


def cmd_against(args):
    """Both versions' pair kernel and overlap batch kernel on the same state in one process,
    alternated call by call: CPU time per call, and the outputs compared bit for bit."""
    import numba as nb

    import overlap_speed
    base_ov, base_fk = load_engine_copy(args.tree, args.copy_dir, "base")
    ov, fk = load_engine_copy(args.mine, args.copy_dir, "mine")
    sim = make_sim(args)
    sim.step(2)
    sim.step(int(args.settle / sim.dt))
    term = next(t for t in sim.force_terms if t.name == "contacts")
    captured = []
    inner = term.apply
    term.apply = lambda ev: (captured.append(ev), inner(ev))
    sim.step(1)
    term.apply = inner
    ev = captured[-1]
    p, s = ev.pairs, ev.shapes
    reuse = args.contact_reuse > 0

    # each call evaluates the active pairs --tile times over (the same work for both versions),
    # so that the pair loop outweighs what a call costs outside it
    tiled = np.tile(ev.active_pairs, args.tile)

    def call(module, arrays, reuse_arrays, active=tiled):
        head = (active, p.a, p.b, s.polyhedra, s.aabb, module.OverlapScratch(*s.scratch),
                ev.bodies, ev.world.is_rubble, term.law, ev.spring_dt,
                module.PairArrays(*arrays))
        if reuse:
            module.pair_contact_reuse_kernel(*head, module.ContactReuse(*reuse_arrays,
                                                                        term.tolerance))
        else:
            module.pair_contact_kernel(*head)

    start = [a.copy() for a in p.arrays]
    start_reuse = [p.reuse_geometry.copy(), p.reused.copy()]
    times = {"base": [], "mine": []}
    outputs = {}
    for r in range(2 * args.repeat + 2):
        label, module = (("base", base_fk), ("mine", fk))[(r + r // 2) % 2]
        arrays = [a.copy() for a in start]
        reuse_arrays = [a.copy() for a in start_reuse]
        spent = 0.0
        for _ in range(args.calls):
            for a, a0 in zip(arrays + reuse_arrays, start + start_reuse):
                a[...] = a0                       # the same work at every call (not timed)
            t0 = time.process_time()
            call(module, arrays, reuse_arrays)
            spent += time.process_time() - t0
        if r >= 2:                                # the first of each: compile / load
            times[label].append(1e3 * spent / args.calls)
        outputs[label] = arrays + reuse_arrays
    identical = all(np.array_equal(x, y, equal_nan=True)
                    for x, y in zip(outputs["base"], outputs["mine"]))
    # the cost of a call with no pair (argument typing, dispatch, the parallel launch): the
    # same for both versions, it dilutes their ratio; reported so that it can be taken off
    overhead = {}
    for label, module in (("base", base_fk), ("mine", fk)):
        arrays = [a.copy() for a in start]
        reuse_arrays = [a.copy() for a in start_reuse]
        none = np.zeros(0, dtype=ev.active_pairs.dtype)
        t0 = time.process_time()
        for _ in range(args.calls):
            call(module, arrays, reuse_arrays, none)
        overhead[label] = round(1e3 * (time.process_time() - t0) / args.calls, 4)
    scene = overlap_speed.build_scene(args.pairs, apart_fraction=0.5)
    geom, wv, wn, wd, pair_a, pair_b, _ = scene
    n = len(pair_a)
    batch = {"base": [], "mine": []}
    results = {}
    for r in range(2 * args.repeat + 2):
        label, module = (("base", base_ov), ("mine", ov))[(r + r // 2) % 2]
        out = (np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n))
        args_b = (pair_a, pair_b, (wv, wn, wd, geom.face_offset, geom.loop_offset,
                                   geom.loop_vertex, geom.vert_offset),
                  module.make_batch_scratch(geom, 1), out)
        module.overlap_batch_kernel(*args_b)
        t0 = time.process_time()
        for _ in range(args.calls):
            module.overlap_batch_kernel(*args_b)
        if r >= 2:
            batch[label].append(1e6 * (time.process_time() - t0) / (args.calls * n))
        results[label] = out
    batch_identical = all(np.array_equal(x, y) for x, y in zip(results["base"], results["mine"]))

    def figures(values):
        return {k: {"min": round(min(v), 4), "median": round(float(np.median(v)), 4)}
                for k, v in values.items()}
    pair_fig, batch_fig = figures(times), figures(batch)
    print(json.dumps({
        "threads": nb.get_num_threads(), "kernel": "reuse" if reuse else "exact",
        "active_pairs": int(ev.active_pairs.size), "tile": args.tile, "touching": int(np.count_nonzero(p.arrays.volume > 0)),
        "pair_kernel_cpu_ms_per_call": pair_fig,
        "pair_kernel_ratio_mine_over_base": {
            k: round(pair_fig["mine"][k] / pair_fig["base"][k], 4) for k in ("min", "median")},
        "pair_outputs_bit_identical": bool(identical),
        "pair_kernel_cpu_ms_per_empty_call": overhead,
        "overlap_batch_cpu_us_per_pair": batch_fig,
        "overlap_batch_ratio_mine_over_base": {
            k: round(batch_fig["mine"][k] / batch_fig["base"][k], 4) for k in ("min", "median")},
        "overlap_outputs_bit_identical": bool(batch_identical)}))
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    for name in ("dump", "time", "against"):
        p = sub.add_parser(name)
        if name == "dump":
            p.add_argument("out")
            p.add_argument("--track-structure", action="store_true")
        if name == "against":
            p.add_argument("tree", help="the baseline version's tree (its dem_core/engine)")
            p.add_argument("mine", help="the version compared with it")
            p.add_argument("--copy-dir", default="/tmp/pair_kernel_copies",
                           help="where their overlap.py and forces.py copies are written")
            p.add_argument("--calls", type=int, default=20, help="kernel calls per block")
            p.add_argument("--tile", type=int, default=1,
                           help="the active pair list repeated this many times per call")
        p.add_argument("--n", type=int, default=300, help="rubble pieces")
        p.add_argument("--steps", type=int, default=600 if name == "dump" else 100)  # not against
        p.add_argument("--dry", action="store_true")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--sleep-speed", type=float, default=0.0, help="m/s (0: off)")
        p.add_argument("--contact-reuse", type=float, default=0.0, help="epsilon (0: off)")
        if name != "dump":
            p.add_argument("--repeat", type=int, default=5)
            p.add_argument("--settle", type=float, default=0.05, help="s before the timing")
            p.add_argument("--pairs", type=int, default=1000)
    p = sub.add_parser("compare")
    p.add_argument("a")
    p.add_argument("b")
    args = ap.parse_args(argv)
    return {"dump": cmd_dump, "time": cmd_time, "against": cmd_against,
            "compare": cmd_compare}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
