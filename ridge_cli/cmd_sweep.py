"""`ridge sweep`: ensembles and parameter sweeps on Dask; `ridge sweep summarize DIR`."""
from __future__ import annotations

import argparse
from pathlib import Path

from ridge_cli.progress import add_quiet_argument

USAGE = ("ridge sweep SWEEP.toml -o DIR [--scheduler ADDRESS] [--workers N] "
         "[--numba-threads T] [--allow-large] [-q]\n       ridge sweep summarize DIR")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "sweep",
        usage=USAGE,
        help="ensembles and parameter sweeps on Dask (resumable) -> DIR; "
             "`ridge sweep summarize DIR` -> bands as CSV and PNG",
        description=(
            "Runs every task of a sweep file on Dask and writes each result into DIR as it "
            "finishes. The sweep file names a base scene ([sweep] base_scene, relative to the "
            "sweep file), the kind of run (kind = \"punch\": build + punch; \"ship\": build + "
            "ship with mode, step and coupling), the outputs to collect, and in [parameters] "
            "the scene fields to vary by dotted name (\"scene.seed\" = { start = 0, stop = 7 }, "
            "\"punch.speed\" = [0.03, 0.05], { start, stop, num } or { start, stop, step }); "
            "the tasks are their cartesian product (names in one [sweep] zip group vary "
            "together). Every task's scene is checked before any task starts. Without "
            "--scheduler a local Dask cluster of --workers processes is started (default: one "
            "per core), each running one task at a time on --numba-threads numba threads; with "
            "--scheduler the tasks go to that running cluster, whose workers must see DIR at the "
            "same path and have this package installed. DIR gets plan.json, sweep.toml, "
            "ridges/*.npz (one per distinct ridge, built once and shared), runs/NAME__HASH/ per "
            "task (result.npz, result.json, scene.toml - the scene it ran - and punch.csv or "
            "ship.csv; renamed into place when complete), logs/, and at the end the summary: "
            "summary.csv (per group of the non-seed parameters: n, mean, std, cv, 5/50/95 % of "
            "each scalar output), bands.csv (mean, std, 5-95 % band of the curves), runs.csv "
            "and summary.png. A rerun skips finished tasks and existing ridges (an interrupted "
            "sweep resumes); a killed worker loses only its running task, which Dask runs "
            "again. Results are seeded by each task's scene.seed, so they are the same on any "
            "number of workers. A progress bar over tasks (with ETA) and the Dask dashboard "
            "address are printed on stderr. Exit status 2 with one line when the sweep file or "
            "an option is invalid (nothing is written then), or when a task failed: one line "
            "per failed task, then the count (the others' results are kept; a rerun retries the "
            "failed ones). `ridge sweep summarize DIR` rewrites the summary from the results "
            "present. With [sweep] design = \"one_at_a_time\" each parameter of several values "
            "varies alone (the others at the base scene's values; one value is a fixed "
            "override), plus one base run, and the summary is the tornado chart: tornado.csv, "
            "tornado.md, tornado.png (change in minimum speed and its time, or in peak "
            "resistance and its depth, at each parameter's low and high value)."),
    )
    parser.add_argument("sweep", metavar="SWEEP.toml",
                        help="sweep file, or the word summarize followed by DIR")
    parser.add_argument("dir", nargs="?", type=Path, default=None, metavar="DIR",
                        help="(summarize only) the sweep's output folder")
    parser.add_argument("-o", "--output", type=Path, default=None, metavar="DIR",
                        help="output folder (created; a folder of the same sweep is resumed)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="address of a running Dask scheduler, e.g. tcp://host:8786 "
                             "(default: start a local cluster)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="worker processes of the local cluster (default: the cores of this "
                             "machine); not with --scheduler")
    parser.add_argument("--numba-threads", type=int, default=1, metavar="T",
                        help="numba threads per local worker process (default 1); not with "
                             "--scheduler (set NUMBA_NUM_THREADS where the workers start)")
    parser.add_argument("--allow-large", action="store_true",
                        help="lift the limits on the plan (10,000 tasks) and on the local "
                             "cluster (--workers and --numba-threads each, and their product, "
                             "at most 4 x the cores of this machine)")
    add_quiet_argument(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ridge_cli.main import CliError

    if args.sweep == "summarize":
        if args.dir is None:
            raise CliError("summarize: needs the sweep's output folder: ridge sweep summarize "
                           "DIR")
        for flag, value in (("-o/--output", args.output), ("--scheduler", args.scheduler),
                            ("--workers", args.workers)):
            if value is not None:
                raise CliError(f"{flag}: not used by `ridge sweep summarize DIR`")
        return _summarize(args.dir, quiet=args.quiet)
    if args.dir is not None:
        raise CliError(f"unexpected argument {str(args.dir)!r} (usage: {USAGE.splitlines()[0]})")
    if args.output is None:
        raise CliError("-o/--output: the output folder DIR is required")
    if args.workers is not None:
        if args.scheduler is not None:
            raise CliError("--workers: sizes the local cluster; with --scheduler the running "
                           "cluster's workers are used")
        if args.workers < 1:
            raise CliError(f"--workers: must be an integer >= 1, got {args.workers}")
    if args.numba_threads < 1:
        raise CliError(f"--numba-threads: must be an integer >= 1, got {args.numba_threads}")
    if args.numba_threads != 1 and args.scheduler is not None:
        raise CliError("--numba-threads: applies to the local cluster; start the remote workers "
                       "with NUMBA_NUM_THREADS set")

    if args.scheduler is None:      # before the plan: a bounded local cluster
        from dem_core.engine.limits import check_workers
        check_workers(args.workers, args.numba_threads, allow_large=args.allow_large,
                      override="pass --allow-large if you mean it")

    from ridge_studies.sweep import load_sweep, run_sweep
    # SweepError, RunLimitError (ValueError) -> one line, exit 2
    sweep = load_sweep(args.sweep, allow_large=args.allow_large)
    report = run_sweep(sweep, args.output, scheduler=args.scheduler, workers=args.workers,
                       numba_threads=args.numba_threads, quiet=args.quiet,
                       allow_large=args.allow_large)
    if not args.quiet:
        print(f"sweep {sweep.name}: {report.ran} tasks run, {report.skipped} done before, "
              f"{len(report.failed)} failed, {report.ridges_submitted} ridges built; "
              f"{report.wall_time:.1f} s wall")
        _print_summary(report.summary)
    if report.failed:
        import sys
        for key, error in report.failed.items():
            print(f"ridge sweep: task {key} failed: {error}", file=sys.stderr)
        raise CliError(f"{len(report.failed)} of {report.tasks} tasks failed (listed above); "
                       f"rerun the same command to retry them")
    return 0


def _print_summary(summary) -> None:
    if summary is None:
        return
    tornado = summary.get("tornado")
    if tornado is not None:       # one-at-a-time design: the tornado table
        outs = tornado["outputs"]
        print("  base run: " + ", ".join(f"{o} {tornado['base'][o]:.4g}" for o in outs))
        for row in tornado["rows"]:
            parts = []
            for o in outs:
                lo, hi = row[f"d_{o}_low"], row[f"d_{o}_high"]
                parts.append(f"d {o} {lo:+.3g} / {hi:+.3g}")
            print(f"  {row['parameter']} {row['low_value']} / {row['high_value']}: "
                  + "; ".join(parts))
        if tornado.get("min_at_end"):
            print(f"  {len(tornado['min_at_end'])} run(s) have their minimum speed at the end "
                  f"of the ride (still slowing; a longer ship.max_time finds the minimum)")
    for g in summary["groups"]:
        parts = []
        for o, s in g["scalars"].items():
            if s["n"]:
                std = "" if s["std"] != s["std"] else f" +- {s['std']:.4g}"
                parts.append(f"{o} {s['mean']:.4g}{std} (5-95 % {s['p5']:.4g}..{s['p95']:.4g})")
        print(f"  {g['label']} (n = {g['runs']}): " + "; ".join(parts))
    if summary["missing"]:
        print(f"  {len(summary['missing'])} of {summary['tasks']} tasks have no result yet")
    print("wrote " + ", ".join(str(f) for f in summary["files"]))


def _summarize(outdir: Path, *, quiet: bool) -> int:
    from ridge_studies.summary import summarize
    summary = summarize(outdir)             # SweepError (ValueError) -> one line, exit 2
    if not quiet:
        print(f"{summary['results']} of {summary['tasks']} tasks have results")
        _print_summary(summary)
    return 0
