"""Punch-test figures: one run's load and ridge resistance against depth (``ridge punch
--plot``), several runs' resistance in one panel (benchmarks). Moved from dem_core.punch."""
from __future__ import annotations

import numpy as np

__all__ = ["plot_punch", "plot_punch_comparison"]


def _figure(ncols):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(6.2 * ncols, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save_figure(fig, path):
    from pathlib import Path

    from ridge_plots import save_figure
    fmt = Path(path).suffix.lower().lstrip(".")
    if fmt not in ("png", "pdf", "svg"):
        raise ValueError(f"plot: figure file must end in .png, .pdf or .svg, got {str(path)!r}")
    return save_figure(fig, path, dpi=120, fmt=fmt)


def plot_punch(path, result, *, title: str | None = None,
               keel_depth: float | None = None):
    """Two panels against depth: the rod load with the open-water curve, and the ridge
    resistance (-force_net, eq. 45), of a punch run's :class:`dem_core.io.results.RunResult`. Written
    atomically (.png/.pdf/.svg)."""
    c = result.columns
    fig = _figure(2)
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(c["depth"], c["force"], label="in the ridge")
    ax1.plot(c["depth"], c["force_open_water"], "--", label="open water")
    ax1.set_xlabel("punch base depth below the waterline (m)")
    ax1.set_ylabel("load on the rod, positive down (N)")
    ax1.legend()
    ax2.plot(c["depth"], c["resistance"], color="C3")
    ax2.axhline(0.0, color="0.6", lw=0.8)
    ax2.set_xlabel("punch base depth below the waterline (m)")
    ax2.set_ylabel("ridge resistance = -(force - force_open_water) (N)")
    for ax in (ax1, ax2):
        if keel_depth:
            ax.axvline(keel_depth, color="0.5", ls=":", lw=1, label="keel depth")
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return _save_figure(fig, path)


def plot_punch_comparison(path, curves: dict, *, title: str | None = None):
    """One panel: ridge resistance (-force_net) against depth for several runs
    (label -> columns: a dict or :func:`dem_core.punch.read_punch_csv`'s result). Written
    atomically."""
    if not curves:
        raise ValueError("curves: need at least one punch CSV")
    fig = _figure(1)
    ax = fig.subplots()
    for label, c in curves.items():
        ax.plot(c["depth"], -np.asarray(c["force_net"]), label=label)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("punch base depth below the waterline (m)")
    ax.set_ylabel("ridge resistance = -force_net (N)")
    ax.grid(alpha=0.3)
    ax.legend()
    if title:
        ax.set_title(title)
    return _save_figure(fig, path)
