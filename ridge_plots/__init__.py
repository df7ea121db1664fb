"""The one home of the post-hoc figures (issue 30: "plots live in one place above the engine"):
PNG/PDF/SVG files drawn with matplotlib from what a run returns or wrote, never during it.

- :mod:`ridge_plots.punch`: a punch test's load and ridge resistance against depth, and
  several runs compared (``ridge punch --plot``, benchmarks/punch_table8.py,
  benchmarks/compare_punch_runs.py);
- :mod:`ridge_plots.profile`: a built ridge's cross-section and plan view against its target
  (``ridge inspect --plot``);
- :mod:`ridge_plots.ship`: a ship run's surge velocity and ridge force, one or more runs, and
  the ridge fx per hull part (``ridge ship --plot``, ``ridge demo``,
  benchmarks/compare_ship_runs.py);
- :mod:`ridge_plots.hull`: a hull's convex decomposition (``ridge hull``'s parts.png).

Layer: just above the engine, below the ship models (``dem_core -> ridge_plots -> models ->
fmu_ridge -> cosim -> studies -> ridge_cli``, tests/project/test_import_contract.py), so that every
caller, models.hull_mesh's ``ridge hull`` outputs included, imports it downwards. It reads
only dem_core (atomic writes, the keel outline) and takes the other layers' results by their
attributes (a run's RunResult, a ProfileMeasurement, a run's columns, a Hull). matplotlib is
imported inside each function: importing a run module never loads it.

What stays with its run: the run-time recorders, which draw while the simulation goes and
belong to its loop and its options: ``ridge_cosim.ship_views`` (the ``--views``/``--animation``
frames, taken every N steps from the live world and the hull pose) and ``models.hull_maps``'
PNG writer (the hull load maps accumulated over the run's steps, written with its maps at the
run's end). They are recordings of a run, not plots of its results.
"""


def save_figure(fig, path, *, dpi: int, fmt: str = "png"):
    """Write ``fig`` to ``path`` atomically (a failed save leaves no partial file) and release
    it from pyplot when pyplot manages it; returns the path as a Path."""
    import sys
    from pathlib import Path

    from dem_core.io.atomic import atomic_path
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)
    pyplot = sys.modules.get("matplotlib.pyplot")
    if pyplot is not None:  # a Figure pyplot does not manage is left alone by close()
        pyplot.close(fig)
    return path
