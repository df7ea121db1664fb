"""Errors of punch runs against a reference run (the README's full-scale punch table, issue 14
item 5), with the accuracy study's definitions (:func:`ridge_studies.accuracy.punch_errors`).

    python benchmarks/compare_punch_runs.py REF RUN [RUN2 ...] --scene SCENE.toml \\
        [--ridge RIDGE.npz] [--plot FIG.png]

REF and RUN are `ridge punch` CSVs, or the checkpoint of a punch run still going or stopped part
way (`ridge punch --checkpoint`): a reference not finished yet is compared over the depth it has
reached. --scene is the runs' scene (a checkpoint's rows need its open-water run, eq. 45);
--ridge the ridge file they punched, for its keel depth (else the scene's keel height).

Per run, one line, on the ridge resistance R = -force_net (N) against the depth of the punch
base (m): the peak resistance and its depth; the plateau (mean R once the base is below the
keel); against REF: the RMS of R - R_ref at the run's depths within REF's depth range, relative
to REF's peak, and the relative differences of the peak and of the plateau; the same RMS after
a running mean of --smooth m of depth on both curves (default: the rubble thickness; the
curve is jagged on the scale of one piece, and two runs of one ridge with other time steps part
on that scale); the rows and the depth reached. REF gets its own figures first. --plot draws
the curves in one figure.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def load_curve(path: Path, scene, keel_depth: float) -> dict:
    """depth (m), resistance (N) and keel_depth (m) of a punch CSV or punch checkpoint."""
    from dem_core.punch import read_punch_checkpoint, read_punch_csv
    run = read_punch_checkpoint(path, scene) if path.suffix == ".npz" else read_punch_csv(path)
    order = np.argsort(run["depth"], kind="stable")
    return dict(depth=run["depth"][order], resistance=-run["force_net"][order],
                keel_depth=keel_depth)


def running_mean(depth, values, window: float):
    """Mean of ``values`` over the rows within +-window/2 of each row's depth (sorted depths)."""
    csum = np.concatenate(([0.0], np.cumsum(values)))
    lo = np.searchsorted(depth, depth - 0.5 * window, side="left")
    hi = np.searchsorted(depth, depth + 0.5 * window, side="right")
    return (csum[hi] - csum[lo]) / (hi - lo)


def _smoothed(curve: dict, window: float) -> dict:
    return dict(curve, resistance=running_mean(curve["depth"], curve["resistance"], window))


def _line(name, curve, errors=None, smoothed=None):
    from ridge_studies.accuracy import punch_plateau
    d, r = curve["depth"], curve["resistance"]
    i = int(np.argmax(r))
    plateau = punch_plateau(d, r, curve["keel_depth"])
    text = f"{name}: peak {r[i]:.3f} N at {d[i]:.4f} m, plateau {plateau:.3f} N"
    if errors is not None:
        text += (f"; RMS/peak {errors['rms']:.4f}, peak error {errors['peak']:.4f}, plateau "
                 f"error {errors['plateau']:.4f}, smoothed RMS/peak {smoothed['rms']:.4f}")
    return text + f"; {d.size} rows to depth {d[-1]:.4f} m"


def main(argv=None) -> int:
    from dem_core.config.scene import load_scene
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reference", type=Path, help="punch CSV or punch checkpoint (.npz)")
    parser.add_argument("runs", type=Path, nargs="+", help="punch CSVs or checkpoints")
    parser.add_argument("--scene", type=Path, required=True, help="the runs' scene")
    parser.add_argument("--ridge", type=Path, help="the ridge file punched (its keel depth)")
    parser.add_argument("--smooth", type=float, default=None,
                        help="running-mean window in depth, m (default: rubble thickness)")
    parser.add_argument("--plot", type=Path)
    args = parser.parse_args(argv)
    scene = load_scene(args.scene)
    keel = scene.ridge.keel_height
    if args.ridge is not None:
        from dem_core.punch import punch_schedule
        from dem_core.io.ridgefile import load_ridge
        keel = punch_schedule(scene, load_ridge(args.ridge)).keel_depth
    smooth = scene.ridge.rubble_thickness if args.smooth is None else args.smooth
    from ridge_studies.accuracy import punch_errors
    ref = load_curve(args.reference, scene, keel)
    print(f"keel depth {keel:.4f} m, smoothing window {smooth:g} m")
    print(_line(f"{args.reference.name} (reference)", ref))
    curves = {args.reference.stem: ref}
    for path in args.runs:
        run = load_curve(path, scene, keel)
        curves[path.stem] = run
        print(_line(path.name, run, punch_errors(run, ref),
                    punch_errors(_smoothed(run, smooth), _smoothed(ref, smooth))))
    if args.plot:
        from ridge_plots.punch import plot_punch_comparison
        plot_punch_comparison(args.plot, {k: dict(depth=c["depth"], force_net=-c["resistance"])
                                          for k, c in curves.items()},
                              title="Punch runs against the reference (eq. 45 net force)")
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
