"""Summary of a sweep folder (``ridge sweep summarize DIR``): bands and distributions as CSV + PNG.

Runs are grouped by the values of the varied parameters other than ``scene.seed`` (a seed-only
ensemble is one group; seeds x speeds gives one group per speed). Per group and output:

- scalar outputs (punch: peak_resistance, peak_depth, plateau_resistance; ship: min_speed,
  time_of_min_speed, mean_speed): n, mean, standard deviation (sample, ddof = 1; empty for
  n < 2), coefficient of variation std / |mean|, the 5th, 50th and 95th percentiles (numpy's
  linear interpolation), min and max -> ``summary.csv``;
- curve outputs (punch: resistance against depth; ship: vx against time): every run's curve is
  interpolated linearly onto one grid of 201 abscissae spanning all runs (a run counts only
  inside its own range); per grid point n, mean, std, 5th and 95th percentile -> ``bands.csv``.

``runs.csv`` has one row per finished task (parameters, scalar outputs, wall time) and
``summary.png`` the bands (mean line, 5-95 % band shaded, mean +- std dashed) and the scalar
distributions (each run a dot; mean +- std bar; 5-95 % range). All files are written atomically.

A one-at-a-time sweep (``design = "one_at_a_time"``) gets the tornado chart instead
(:func:`tornado_rows`): ``runs.csv``, ``tornado.csv``, ``tornado.md``, ``tornado.png``.
"""
from __future__ import annotations

import csv
import json
import math
import warnings
from pathlib import Path

import numpy as np

from ridge_studies.sweep_files import (OUTPUTS, SEED_FIELD, SweepError, collect_outputs, run_dir,
                                       task_done)

__all__ = ["CURVES", "GRID_POINTS", "TORNADO_OUTPUTS", "load_results", "summarize",
           "tornado_rows"]

GRID_POINTS = 201
# curve output -> (x column, y column, x label, y label)
CURVES = {
    "resistance_curve": ("depth", "resistance", "depth of the punch base (m)",
                         "ridge resistance -force_net (N)"),
    "velocity_curve": ("time", "vx", "time (s)", "surge velocity vx (m/s)"),
}
# one-at-a-time sweeps: the outputs of the tornado chart, per kind
TORNADO_OUTPUTS = {"ship": ("min_speed", "time_of_min_speed"),
                   "punch": ("peak_resistance", "peak_depth")}
SCALAR_STATS = ("n", "mean", "std", "cv", "p5", "p50", "p95", "min", "max")
BAND_STATS = ("n", "mean", "std", "p5", "p95")


def load_plan(outdir) -> dict:
    outdir = Path(outdir)
    plan_file = outdir / "plan.json"
    if not outdir.is_dir():
        raise SweepError(f"DIR: {str(outdir)!r} is not a folder")
    if not plan_file.is_file():
        raise SweepError(f"DIR: {str(outdir)!r} holds no sweep (no plan.json; run `ridge sweep "
                         f"SWEEP.toml -o DIR` first)")
    try:
        plan = json.loads(plan_file.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SweepError(f"DIR: {str(plan_file)!r} is damaged: {exc}") from None
    if not isinstance(plan, dict) or plan.get("kind") not in OUTPUTS or "tasks" not in plan:
        raise SweepError(f"DIR: {str(plan_file)!r} is not a sweep plan")
    return plan


def load_results(outdir, plan: dict | None = None) -> list:
    """[(task entry of the plan, result.json record, columns dict)] of the finished tasks."""
    plan = load_plan(outdir) if plan is None else plan
    found = []
    for task in plan["tasks"]:
        if not task_done(outdir, task["key"]):
            continue
        folder = run_dir(outdir, task["key"])
        record = json.loads((folder / "result.json").read_text(encoding="utf-8"))
        with np.load(folder / "result.npz", allow_pickle=False) as data:
            columns = {k: data[k] for k in data.files}
        found.append((task, record, columns))
    return found


def _scalar_stats(values) -> dict:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    n = int(v.size)
    if n == 0:
        return dict(n=0, **{k: math.nan for k in SCALAR_STATS[1:]})
    mean = float(np.mean(v))
    std = float(np.std(v, ddof=1)) if n > 1 else math.nan
    cv = std / abs(mean) if n > 1 and mean != 0 else math.nan
    p5, p50, p95 = (float(x) for x in np.percentile(v, [5, 50, 95]))
    return dict(n=n, mean=mean, std=std, cv=cv, p5=p5, p50=p50, p95=p95, min=float(v.min()),
                max=float(v.max()))


def _band(curves, grid) -> dict:
    """Per grid point statistics over the runs whose curve covers it."""
    ys = np.full((len(curves), grid.size), np.nan)
    for i, (x, y) in enumerate(curves):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.size == 0:
            continue
        order = np.argsort(x, kind="stable")
        x, y = x[order], y[order]
        inside = (grid >= x[0]) & (grid <= x[-1])
        ys[i, inside] = np.interp(grid[inside], x, y)
    n = np.sum(np.isfinite(ys), axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(ys, axis=0)
        std = np.where(n > 1, np.nanstd(ys, axis=0, ddof=1), np.nan)
        p5 = np.nanpercentile(ys, 5, axis=0)
        p95 = np.nanpercentile(ys, 95, axis=0)
    return dict(n=n, mean=mean, std=std, p5=p5, p95=p95)


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(v) else f"{float(v) + 0.0:.10g}"    # no "-0"
    if isinstance(v, list):
        return " ".join(_fmt(x) for x in v)
    return str(v)


def _write_csv(path: Path, header, rows) -> None:
    from dem_core.io.atomic import atomic_path
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(header)
            for row in rows:
                w.writerow([_fmt(v) for v in row])


def _group_label(names, values) -> str:
    if not names:
        return "all"
    return ", ".join(f"{n.split('.')[-1]}={_fmt(v)}" for n, v in zip(names, values))


def summarize(outdir, *, plot: bool = True) -> dict:
    """Write summary.csv, bands.csv, runs.csv (and summary.png) for the sweep in ``outdir``.

    Returns dict(tasks, results, missing (keys), groups: [dict(label, params, scalars: {output:
    stats}, bands: {output: dict(x, n, mean, std, p5, p95)})], files: [paths])."""
    outdir = Path(outdir)
    plan = load_plan(outdir)
    kind = plan["kind"]
    outputs = plan.get("outputs") or list(OUTPUTS[kind])
    scalar_outs = [o for o in outputs if OUTPUTS[kind][o][0] == "scalar"]
    curve_outs = [o for o in outputs if OUTPUTS[kind][o][0] == "curve"]
    results = load_results(outdir, plan)
    done = {t["key"] for t, _, _ in results}
    missing = [t["key"] for t in plan["tasks"] if t["key"] not in done]
    varied = list(plan.get("varied", []))
    if plan.get("design") == "one_at_a_time":
        return _summarize_tornado(outdir, plan, kind, results, missing, scalar_outs, plot)
    group_names = [p for p in varied if p != SEED_FIELD]

    # labels name one parameter per zip group (the others vary with it)
    followers = {n for g in plan.get("zip", []) for n in g[1:]}
    label_names = [p for p in group_names if p not in followers]
    groups = {}
    for task, record, columns in results:
        gkey = json.dumps([task["params"][p] for p in group_names])
        groups.setdefault(gkey, []).append((task, record, columns))

    grids = {}
    for o in curve_outs:
        xcol = CURVES[o][0]
        xs = [c[xcol] for _, _, c in results if c[xcol].size]
        if xs:
            lo = min(float(np.min(x)) for x in xs)
            hi = max(float(np.max(x)) for x in xs)
            grids[o] = np.linspace(lo, hi, GRID_POINTS)

    summary_groups = []
    for gkey, members in groups.items():
        values = json.loads(gkey)
        entry = dict(label=_group_label(label_names,
                                        [v for p, v in zip(group_names, values)
                                         if p in label_names]),
                     params=dict(zip(group_names, values)), runs=len(members), scalars={},
                     bands={})
        for o in scalar_outs:
            entry["scalars"][o] = _scalar_stats([r["outputs"].get(o) for _, r, _ in members])
            entry["scalars"][o]["values"] = [r["outputs"].get(o) for _, r, _ in members]
        for o in curve_outs:
            if o not in grids:
                continue
            xcol, ycol = CURVES[o][:2]
            band = _band([(c[xcol], c[ycol]) for _, _, c in members], grids[o])
            band["x"] = grids[o]
            entry["bands"][o] = band
        summary_groups.append(entry)

    files = []
    # runs.csv
    header = ["key", "name"] + varied + scalar_outs + ["wall_time"]
    rows = [[t["key"], t["name"]] + [t["params"][p] for p in varied]
            + [r["outputs"].get(o, math.nan) for o in scalar_outs] + [r.get("wall_time")]
            for t, r, _ in results]
    _write_csv(outdir / "runs.csv", header, rows)
    files.append(outdir / "runs.csv")
    # summary.csv
    header = group_names + ["output", "unit"] + list(SCALAR_STATS)
    rows = []
    for g in summary_groups:
        for o in scalar_outs:
            s = g["scalars"][o]
            rows.append([g["params"][p] for p in group_names] + [o, OUTPUTS[kind][o][1]]
                        + [s[k] for k in SCALAR_STATS])
    _write_csv(outdir / "summary.csv", header, rows)
    files.append(outdir / "summary.csv")
    # bands.csv
    if curve_outs:
        header = group_names + ["output", "x_name", "x", "unit"] + list(BAND_STATS)
        rows = []
        for g in summary_groups:
            for o, band in g["bands"].items():
                for i in range(band["x"].size):
                    rows.append([g["params"][p] for p in group_names]
                                + [o, CURVES[o][0], band["x"][i], OUTPUTS[kind][o][1]]
                                + [band[k][i] for k in BAND_STATS])
        _write_csv(outdir / "bands.csv", header, rows)
        files.append(outdir / "bands.csv")
    if plot and results:
        _plot(outdir / "summary.png", plan, kind, summary_groups, scalar_outs, curve_outs)
        files.append(outdir / "summary.png")
    return dict(tasks=len(plan["tasks"]), results=len(results), missing=missing,
                groups=summary_groups, files=files)


def _plot(path, plan, kind, groups, scalar_outs, curve_outs):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dem_core.io.atomic import atomic_path

    panels = [("curve", o) for o in curve_outs if any(o in g["bands"] for g in groups)] + \
        [("scalar", o) for o in scalar_outs]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.0), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (what, o) in zip(axes[0], panels):
        if what == "curve":
            _, _, xlabel, ylabel = CURVES[o]
            for i, g in enumerate(groups):
                band = g["bands"].get(o)
                if band is None:
                    continue
                c = colors[i % len(colors)]
                x = band["x"]
                ax.fill_between(x, band["p5"], band["p95"], color=c, alpha=0.25, lw=0)
                ax.plot(x, band["mean"], color=c, lw=1.6, label=f"{g['label']} (n = {g['runs']})")
                ax.plot(x, band["mean"] - band["std"], color=c, lw=0.8, ls="--")
                ax.plot(x, band["mean"] + band["std"], color=c, lw=0.8, ls="--")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            ax.set_title(f"{o}: mean, mean +- std (dashed), 5-95 % (shaded)", fontsize=9)
            ax.legend(fontsize=7)
        else:
            unit = OUTPUTS[kind][o][1]
            rng = np.random.default_rng(0)
            for i, g in enumerate(groups):
                s = g["scalars"][o]
                vals = np.asarray([v for v in s["values"] if v is not None], dtype=float)
                c = colors[i % len(colors)]
                ax.plot(i + 0.08 * rng.standard_normal(vals.size), vals, "o", color=c, ms=4,
                        alpha=0.7)
                if s["n"]:
                    ax.plot([i + 0.25, i + 0.25], [s["p5"], s["p95"]], color=c, lw=5,
                            alpha=0.35, solid_capstyle="butt")
                    err = 0.0 if not math.isfinite(s["std"]) else s["std"]
                    ax.errorbar([i + 0.25], [s["mean"]], yerr=[err], color=c, capsize=4,
                                marker="_", ms=12)
            ax.set_xticks(range(len(groups)))
            ax.set_xticklabels([g["label"] for g in groups], rotation=20, fontsize=7)
            ax.set_xlim(-0.6, len(groups) - 0.4)
            ax.set_ylabel(f"{o} ({unit})")
            ax.set_title(f"{o}: runs, mean +- std, 5-95 %", fontsize=9)
    fig.suptitle(f"sweep {plan.get('name')} ({kind}): {sum(g['runs'] for g in groups)} of "
                 f"{len(plan['tasks'])} tasks", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
# One-at-a-time sweeps: the tornado chart
# --------------------------------------------------------------------------------------------
def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _output_value(kind, record, columns, name) -> float:
    """An output of one run: from result.json, else computed from its columns (results written
    before the output existed)."""
    value = record.get("outputs", {}).get(name)
    if value is None:
        try:
            value = collect_outputs(kind, columns, record.get("info") or {}).get(name)
        except (KeyError, ValueError, TypeError):
            value = None
    return math.nan if value is None else float(value)


def tornado_rows(plan: dict, results: list) -> dict:
    """The tornado chart of a one-at-a-time sweep: dict(outputs, base: {output: value} of the
    base run (NaN when it has no result), rows: one per varied parameter, largest bar first).

    A row: parameter, base_value, low_value / high_value (the parameter's smallest and largest
    value; for non-numbers the first and last listed), runs (its tasks with a result), and per
    output o: o_low, o_high (the runs' values), d_o_low, d_o_high (minus the base run's),
    d_o_low_pct, d_o_high_pct (% of the base run's value), swing_o = max(0, d_low, d_high) -
    min(0, d_low, d_high) (the bar's length as drawn: from the base out to both ends). Rows are
    sorted by the first output's swing (descending; ties by the next output's), rows without
    both results last."""
    kind = plan["kind"]
    outs = TORNADO_OUTPUTS[kind]
    by_key = {t["key"]: (t, r, c) for t, r, c in results}
    base = dict.fromkeys(outs, math.nan)
    for t in plan["tasks"]:
        if t.get("varies") is None and t["key"] in by_key:
            _, r, c = by_key[t["key"]]
            base = {o: _output_value(kind, r, c, o) for o in outs}
    base_values = plan.get("base_values", {})
    rows = []
    for p in plan.get("varied", []):
        values = list(plan["parameters"][p])
        if all(_number(v) for v in values):
            ordered = sorted(values)
        else:
            ordered = values
        low, high = ordered[0], ordered[-1]
        ran = {}
        for t in plan["tasks"]:
            if t.get("varies") == p and t["key"] in by_key:
                _, r, c = by_key[t["key"]]
                ran[json.dumps(t["params"][p])] = {o: _output_value(kind, r, c, o) for o in outs}
        row = dict(parameter=p, base_value=base_values.get(p), low_value=low, high_value=high,
                   runs=len(ran))
        for o in outs:
            for end, v in (("low", low), ("high", high)):
                if v == base_values.get(p):             # a listed base value: the base run
                    got = base[o]
                else:
                    got = ran.get(json.dumps(v), {}).get(o, math.nan)
                d = got - base[o]
                row[f"{o}_{end}"] = got
                row[f"d_{o}_{end}"] = d
                row[f"d_{o}_{end}_pct"] = (100.0 * d / base[o] if base[o] not in (0.0,)
                                           and math.isfinite(base[o]) else math.nan)
            dl, dh = row[f"d_{o}_low"], row[f"d_{o}_high"]
            row[f"swing_{o}"] = (max(0.0, dl, dh) - min(0.0, dl, dh)
                                 if math.isfinite(dl) and math.isfinite(dh) else math.nan)
        rows.append(row)

    def order(row):
        return tuple((0, -row[f"swing_{o}"]) if math.isfinite(row[f"swing_{o}"]) else (1, 0.0)
                     for o in outs)
    rows.sort(key=order)
    # ship runs whose minimum is their first or last row: the ship never slowed below its entry
    # speed, or the ride ended while it was still slowing (not a minimum of the passage)
    at_start, at_end = [], []
    if kind == "ship":
        for t, _, c in results:
            vx = np.asarray(c.get("vx", []), dtype=float)
            if vx.size > 1:
                k = int(np.argmin(vx))
                (at_start if k == 0 else at_end if k == vx.size - 1 else [])\
                    .append(t["name"])
    return dict(outputs=outs, base=base, rows=rows, min_at_start=at_start, min_at_end=at_end)


def _tornado_columns(outs):
    cols = ["rank", "parameter", "base_value", "low_value", "high_value", "runs"]
    for o in outs:
        cols += [f"{o}_low", f"{o}_high", f"d_{o}_low", f"d_{o}_high", f"d_{o}_low_pct",
                 f"d_{o}_high_pct", f"swing_{o}"]
    return cols


def _md(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(v) else f"{float(v) + 0.0:.4g}"
    return _fmt(v)


def _tornado_markdown(plan, kind, tornado) -> str:
    outs = tornado["outputs"]
    units = {o: OUTPUTS[kind][o][1] for o in outs}
    base = tornado["base"]
    lines = [f"Sweep {plan.get('name')} (one at a time, {len(plan['tasks'])} tasks): base run "
             + ", ".join(f"{o} = {_md(base[o])} {units[o]}" for o in outs) + ".", ""]
    head = ["parameter", "base", "low / high"]
    for o in outs:
        head += [f"d {o} low ({units[o]})", f"d {o} high ({units[o]})"]
        if units[o] != "s":
            head += [f"d {o} low (%)", f"d {o} high (%)"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for row in tornado["rows"]:
        cells = [row["parameter"], _md(row["base_value"]),
                 f"{_md(row['low_value'])} / {_md(row['high_value'])}"]
        for o in outs:
            cells += [_md(row[f"d_{o}_low"]), _md(row[f"d_{o}_high"])]
            if units[o] != "s":
                cells += [_md(row[f"d_{o}_low_pct"]), _md(row[f"d_{o}_high_pct"])]
        lines.append("| " + " | ".join(cells) + " |")
    for key, what in (("min_at_start", "at its first row (it never slowed below its entry "
                                       "speed)"),
                      ("min_at_end", "at its last row (the ride ended while the ship was still "
                                     "slowing: a longer ship.max_time finds the minimum)")):
        names = tornado.get(key) or []
        if names:
            lines += ["", f"{len(names)} run(s) have the minimum speed {what}: "
                      + ", ".join(names) + "."]
    return "\n".join(lines) + "\n"


def _summarize_tornado(outdir, plan, kind, results, missing, scalar_outs, plot) -> dict:
    """runs.csv, tornado.csv, tornado.md and tornado.png of a one-at-a-time sweep."""
    varied = list(plan.get("varied", []))
    files = []
    header = ["key", "name", "varies"] + varied + scalar_outs + ["wall_time"]
    rows = [[t["key"], t["name"], t.get("varies") or "base"] + [t["params"][p] for p in varied]
            + [r["outputs"].get(o, math.nan) for o in scalar_outs] + [r.get("wall_time")]
            for t, r, _ in results]
    _write_csv(outdir / "runs.csv", header, rows)
    files.append(outdir / "runs.csv")
    tornado = tornado_rows(plan, results)
    cols = _tornado_columns(tornado["outputs"])
    _write_csv(outdir / "tornado.csv", cols,
               [[i + 1] + [row[c] for c in cols[1:]] for i, row in enumerate(tornado["rows"])])
    files.append(outdir / "tornado.csv")
    from dem_core.io.atomic import atomic_path
    with atomic_path(outdir / "tornado.md") as tmp:
        tmp.write_text(_tornado_markdown(plan, kind, tornado), encoding="utf-8")
    files.append(outdir / "tornado.md")
    if plot and results:
        _plot_tornado(outdir / "tornado.png", plan, kind, tornado)
        files.append(outdir / "tornado.png")
    return dict(tasks=len(plan["tasks"]), results=len(results), missing=missing, groups=[],
                tornado=tornado, files=files)


def _plot_tornado(path, plan, kind, tornado):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dem_core.io.atomic import atomic_path

    outs = tornado["outputs"]
    rows = tornado["rows"]
    n = max(1, len(rows))
    fig, axes = plt.subplots(1, len(outs), figsize=(6.5 * len(outs), 1.4 + 0.55 * n),
                             squeeze=False)
    y = np.arange(len(rows))[::-1]          # the largest bar on top
    for ax, o in zip(axes[0], outs):
        unit = OUTPUTS[kind][o][1]
        base = tornado["base"][o]
        for yi, row in zip(y, rows):
            # the low value's bar above the high value's: both visible on the same side
            for end, color, dy in (("low", "tab:blue", 0.18), ("high", "tab:orange", -0.18)):
                d = row[f"d_{o}_{end}"]
                if math.isfinite(d):
                    ax.barh(yi + dy, d, height=0.34, color=color, alpha=0.85,
                            label=f"at the {end} value" if yi == y[0] else None)
                    pct = row[f"d_{o}_{end}_pct"]
                    text = f"{d:+.3g}" + (f" ({pct:+.1f} %)" if unit != "s" and
                                           math.isfinite(pct) else "")
                    ax.annotate(text, (d, yi + dy), xytext=(3 if d >= 0 else -3, 0),
                                textcoords="offset points", va="center", fontsize=7,
                                ha="left" if d >= 0 else "right")
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_yticks(y)
        ax.set_yticklabels([f"{r['parameter']}\n{_md(r['low_value'])} / {_md(r['base_value'])}"
                            f" / {_md(r['high_value'])}" for r in rows], fontsize=7)
        ax.set_xlabel(f"change in {o} against the base run ({unit})")
        ax.set_title(f"{o}: base {_md(base)} {unit}", fontsize=9)
        lo, hi = ax.get_xlim()
        pad = 0.35 * (hi - lo)
        ax.set_xlim(lo - pad, hi + pad)
        if rows:
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"sweep {plan.get('name')} ({kind}, one at a time): each parameter at its "
                 f"low / base / high value, the others at the base scene's", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
