"""Errors of ship runs against a reference run (the README's full-scale tables, issue 14 item 5).

    python benchmarks/compare_ship_runs.py REF.csv RUN.csv [RUN2.csv ...] [--plot FIG.png]

REF and RUN are `ridge ship` CSVs. Per run, one line: the RMS of the surge-velocity difference
over the common time span (RUN interpolated on REF's times) relative to REF's arrival speed (its
first vx), the minimum speed and its time, the peak ridge force fx and its time, the
time-weighted mean ridge fx from the first contact to the end, and when the run ended. REF gets
the same figures first. --plot draws all curves in one figure (ridge_plots.ship.plot_ship).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def figures(run: dict) -> dict:
    t, vx, fx = run["time"], run["vx"], run["ridge_fx"]
    i, j = int(np.argmin(vx)), int(np.argmin(fx))
    contact = np.flatnonzero(fx != 0.0)
    mean = 0.0
    if contact.size > 1:
        k = contact[0]
        mean = float(np.trapezoid(fx[k:], t[k:]) / (t[-1] - t[k]))
    return dict(min_speed=float(vx[i]), min_speed_time=float(t[i]), peak_fx=float(fx[j]),
                peak_fx_time=float(t[j]), mean_fx=mean, end_time=float(t[-1]),
                end_speed=float(vx[-1]))


def rms_relative(reference: dict, run: dict) -> float:
    t_ref, v_ref = reference["time"], reference["vx"]
    common = (t_ref >= run["time"][0]) & (t_ref <= run["time"][-1])
    diff = np.interp(t_ref[common], run["time"], run["vx"]) - v_ref[common]
    return float(np.sqrt(np.mean(diff ** 2)) / abs(v_ref[0]))


def _line(name, f, rms=None):
    head = f"{name}: " + (f"RMS vx {rms:.2e} of arrival, " if rms is not None else "")
    return (head + f"min speed {f['min_speed']:.4f} m/s at {f['min_speed_time']:.2f} s, peak ridge "
            f"fx {f['peak_fx']:.1f} N at {f['peak_fx_time']:.2f} s, mean {f['mean_fx']:.2f} N, "
            f"ends {f['end_time']:.2f} s at {f['end_speed']:.4f} m/s")


def main(argv=None) -> int:
    from ridge_cosim.ship_run import read_ship_csv
    from ridge_plots.ship import plot_ship

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reference", type=Path)
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--plot", type=Path)
    args = parser.parse_args(argv)
    ref = read_ship_csv(args.reference)
    print(_line(f"{args.reference.name} (reference)", figures(ref)))
    curves = {args.reference.stem: ref}
    for path in args.runs:
        run = read_ship_csv(path)
        curves[path.stem] = run
        print(_line(path.name, figures(run), rms_relative(ref, run)))
    if args.plot:
        plot_ship(args.plot, curves)
    return 0


if __name__ == "__main__":
    sys.exit(main())
