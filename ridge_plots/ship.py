"""Ship-run figures from a run's columns (a ship run's :class:`dem_core.io.results.RunResult`
or a ship CSV read back): surge velocity and ridge force of one or more runs (``ridge ship --plot``,
``ridge demo``, benchmarks/compare_ship_runs.py), the ridge fx per hull part (``ridge demo``).
Moved from ridge_cosim.ship_run (which re-exports :func:`part_names_of`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["part_names_of", "plot_part_forces", "plot_ship"]


def plot_ship(path, curves: dict, *, title: str | None = None) -> Path:
    """PNG of surge velocity and ridge force (x and z) against time for one or more runs
    (``curves``: {label: columns dict}); with the per-part columns of ``loads`` in the first
    run, a fourth panel of its ridge fx per hull part; written atomically."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ridge_plots import save_figure
    # with the loads of --loads (the first run's), a fourth panel: ridge fx per hull part
    first = next(iter(curves.values()))
    parts = [name[len("ridge_fx_"):] for name in first if name.startswith("ridge_fx_")
             and not name.endswith(("_bottom", "_side"))]
    rows = 4 if parts else 3
    fig, axes = plt.subplots(rows, 1, figsize=(8, 3 * rows), sharex=True)
    for label, c in curves.items():
        axes[0].plot(c["time"], c["vx"], label=label)
        axes[1].plot(c["time"], c["ridge_fx"], label=label)
        axes[2].plot(c["time"], c["ridge_fz"], label=label)
    axes[0].set_ylabel("surge velocity vx [m/s]")
    axes[1].set_ylabel("ridge force fx [N]")
    axes[2].set_ylabel("ridge force fz [N]")
    if parts:
        for name in parts:
            axes[3].plot(first["time"], first[f"ridge_fx_{name}"], label=name)
        axes[3].set_ylabel("ridge fx per hull part [N]")
        axes[3].legend(fontsize=7, ncol=min(5, len(parts)))
    axes[-1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend()
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def part_names_of(columns) -> list[str]:
    """The hull parts of a run with the columns of ``loads`` (``ridge_fx_<part>``, the regions
    ``*_bottom``/``*_side`` left out), in column order; [] without them."""
    return [name[len("ridge_fx_"):] for name in columns if name.startswith("ridge_fx_")
            and not name.endswith(("_bottom", "_side"))]


def plot_part_forces(path, columns, *, title: str | None = None) -> Path:
    """PNG of the ridge force fx on each hull part against time (the columns of ``loads``:
    ``ridge_fx_<part>``) with the total ridge fx (their sum) drawn over them, and the share of
    each part in the time-integrated fx in the legend; written atomically. ValueError when the
    columns have no per-part forces."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ridge_plots import save_figure
    parts = part_names_of(columns)
    if not parts:
        raise ValueError("plot_part_forces: the run has no ridge_fx_<part> columns (run it "
                         "with loads)")
    t = np.asarray(columns["time"], dtype=float)

    def integral(y):
        y = np.asarray(y, dtype=float)
        return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if t.size > 1 else 0.0
    total = integral(columns["ridge_fx"])
    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.plot(t, columns["ridge_fx"], color="k", lw=1.2, ls="--", zorder=5,
            label="total ridge fx (sum)")
    for name in parts:
        share = (f" ({100 * integral(columns[f'ridge_fx_{name}']) / total + 0.0:.0f} %)"
                 if total else "")
        ax.plot(t, columns[f"ridge_fx_{name}"], lw=1.4, label=f"{name}{share}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("ridge force fx on the hull [N]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=2, title="hull part (share of the impulse)" if total else None,
              title_fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
