"""The built ridge's profile figure (``ridge inspect --plot``): cross-section and plan view
of a :func:`dem_core.ridge.measure.measure_ridge` measurement against the target. Moved from
dem_core.ridge.measure."""
from __future__ import annotations

import numpy as np

__all__ = ["plot_profile"]


def plot_profile(path, measurement, ridge, water_density: float,
                 title: str | None = None):
    """PNG (atomic) of a :class:`dem_core.ridge.measure.ProfileMeasurement`: the cross-section
    (x-z ice fraction, target outline, built envelope) and the plan view (depth of the deepest
    ice per x-y column); returns the path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dem_core.rubble import keel
    from ridge_plots import save_figure
    m, rep = measurement.maps, measurement.report
    H, cx = float(ridge.keel_height), float(ridge.center_x)
    z_u = keel.level_ice_underside(ridge, water_density)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 9), sharex=True,
                                   gridspec_kw=dict(height_ratios=(1, 1.3)))
    im = ax1.pcolormesh(m.x_edges, -m.z_edges, np.ma.masked_equal(m.fraction_xz.T, 0.0),
                        cmap="Blues", vmin=0.0,
                        vmax=max(1.0 - ridge.void_fraction, float(np.max(m.fraction_xz))) * 1.1,
                        shading="flat")
    fig.colorbar(im, ax=ax1, label="ice fraction (mean over y)")
    hw_u, hw_b = keel.half_width_at(ridge, z_u), 0.5 * ridge.keel_width
    ax1.plot([cx - hw_u, cx - hw_b, cx + hw_b, cx + hw_u, cx - hw_u], [-z_u, H, H, -z_u, -z_u],
             "r-", lw=1.5, label="target profile")
    zc = m.z_centres
    ok = np.isfinite(m.row_left)
    ax1.plot(m.row_left[ok], -zc[ok], "k--", lw=1, label="built envelope")
    ax1.plot(m.row_right[ok], -zc[ok], "k--", lw=1)
    ax1.axhline(rep["keel_depth"]["achieved"], color="orange", lw=1,
                label=f"keel depth P95 {rep['keel_depth']['achieved']:.3f} m")
    ax1.set_ylim(max(H, float(np.nanmax(-m.z_edges))) * 1.05, min(0.0, -m.z_edges[-1]))
    ax1.set_ylabel("depth below waterline [m]")
    ax1.set_title("cross-section" + (f": {title}" if title else ""))
    ax1.legend(loc="lower right", fontsize=8)
    im2 = ax2.pcolormesh(m.x_edges, m.y_edges, m.deepest_xy.T, cmap="viridis_r", vmin=0.0,
                         vmax=max(H, float(np.nanmax(m.deepest_xy))), shading="flat")
    fig.colorbar(im2, ax=ax2, label="depth of the deepest ice [m]")
    strip = rep["central_half_width"]
    for x in (cx - strip, cx + strip):
        ax2.axvline(x, color="w", lw=0.8, ls=":")
    ax2.axvline(cx, color="r", lw=1, label="center_x")
    for x in (cx - hw_u, cx + hw_u):
        ax2.axvline(x, color="r", lw=0.8, ls="--")
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    ax2.set_title("plan view (not to scale; dotted: keel-depth strip, dashed: target width)",
                  fontsize=10)
    fig.subplots_adjust(left=0.09, right=0.98, top=0.96, bottom=0.06, hspace=0.12)
    return save_figure(fig, path, dpi=100)
