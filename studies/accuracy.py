"""What accuracy costs in time (``ridge study accuracy``): each accuracy knob swept one at a time
around the scene's settings, every setting run and timed, its error measured against the finest
setting of that knob.

Knobs (``KNOBS``; a knob's values are listed coarse to fine, the last is the reference):

ship scenes (errors of the surge-velocity curve against the reference run):

* ``step`` — the communication step H of the Gauss–Seidel co-simulation; reference: the
  monolithic run (no communication step);
* ``coupling`` — Gauss–Seidel, Jacobi, Jacobi with input extrapolation, error-controlled
  (tolerance ``coupling_tolerance``) at the base step; reference: the monolithic run;
* ``frac`` — the DEM time-step fraction of the monolithic run; reference: the smallest;
* ``sleep`` — the sleep speed (m/s, :mod:`dem_core.sleep`) of the monolithic run; reference: 0
  (sleeping off, every piece simulated at every step).

punch scenes (errors of the force–depth curve against the reference run):

* ``frac``, ``sleep`` — as above; ``speed`` — punch speed x 2, x 1, x 0.5 (the slowest is the
  reference).

Errors. Ship: ``rms`` = RMS of vx(t) − vx_ref(t) over the common times / the arrival speed;
``min_speed`` = |min vx − min vx_ref| / arrival speed; ``min_time`` = |t(min vx) − t_ref| s;
``mean_force`` = |time-mean ridge fx − ref| / |ref|. Punch: ``rms`` = RMS of the resistance − the
reference resistance at the same depths / the reference peak; ``peak`` and ``plateau`` =
relative differences of the peak and plateau (mean resistance once the base is below the keel).
The first error named is the one ``--tolerance`` applies to.

Outputs in DIR: ``fmus/`` (ship scenes: the FMUs, built once), ``runs/<knob>=<value>.json`` (one per run, written atomically as each finishes;
a rerun skips them, so an interrupted study resumes), ``study.csv`` (one row per run: knob,
value, wall_s, the errors, DEM steps, pieces), ``<knob>.png`` (error against wall time, log
axes, the Pareto front marked), and the printed recommendation: per knob the cheapest setting
whose error meets the tolerance, and the combined setting of those, run and measured.

Runs go in parallel over ``workers`` processes (default: the machine's cores), each with
NUMBA_NUM_THREADS = 1.
"""
from __future__ import annotations

import csv
import json
import math
import multiprocessing
import os
import time as _time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["KNOBS", "Setting", "plan_study", "run_study"]

#: knob -> (scene kinds, values coarse -> fine; the last is the reference)
KNOBS = {
    "ship": {
        "step": [0.04, 0.02, 0.01, 0.005, "monolithic"],
        "coupling": ["jacobi", "jacobi+extrapolation", "gauss-seidel", "error-controlled",
                     "monolithic"],
        "frac": [0.2, 0.1, 0.05],
        "sleep": [0.01, 0.003, 0.001, 0.0],
    },
    "punch": {
        "frac": [0.2, 0.1, 0.05],
        "speed": [2.0, 1.0, 0.5],
        "sleep": [0.01, 0.003, 0.001, 0.0],
    },
}
ERRORS = {"ship": ("rms", "min_speed", "min_time", "mean_force"),
          "punch": ("rms", "peak", "plateau")}
BASE_STEP = 0.01  # s, communication step of the ship knobs other than ``step``
COUPLING_TOLERANCE = 3e-4


@dataclass(frozen=True)
class Setting:
    knob: str
    value: object

    @property
    def key(self) -> str:
        return f"{self.knob}={self.value}"


def plan_study(scene, knobs=None) -> list[Setting]:
    """The settings of the study (every value of every chosen knob; shared references once)."""
    kind = scene.kind
    if kind not in KNOBS:
        raise ValueError(f"scene.kind: {kind!r}; the accuracy study takes ship or punch scenes")
    available = KNOBS[kind]
    knobs = list(available) if not knobs else list(knobs)
    unknown = [k for k in knobs if k not in available]
    if unknown:
        raise ValueError(f"--knobs: {unknown[0]!r} is not a knob of a {kind} scene; knobs: "
                         f"{', '.join(available)}")
    settings = []
    for knob in knobs:
        settings.extend(Setting(knob, v) for v in available[knob])
    return settings


#: The coupling knob's values as run_ship options.
COUPLING_OPTIONS = {"gauss-seidel": {}, "jacobi": dict(coupling="jacobi"),
                    "jacobi+extrapolation": dict(coupling="jacobi", extrapolation=True),
                    "error-controlled": dict(tolerance=COUPLING_TOLERANCE)}


def _ship_run(scene, ridge, *, step, coupling, frac, max_time, fmus, sleep=None):
    """A monolithic run (step or coupling "monolithic") or a co-simulation at ``step`` with
    ``coupling``; ``frac`` and ``sleep`` (sleep speed) None = the scene's."""
    from cosim.ship_run import run_ship
    kwargs = dict(max_time=max_time, frac=None if frac is None else float(frac),
                  sleep_speed=None if sleep is None else float(sleep))
    if step == "monolithic" or coupling == "monolithic":
        return run_ship(scene, ridge, mode="monolithic", **kwargs)
    return run_ship(scene, ridge, mode="cosim", step=float(step), fmus=fmus,
                    **COUPLING_OPTIONS[coupling], **kwargs)


def _punch_run(scene, ridge, *, frac, speed_factor, max_time, sleep=None):
    """The punch with ``frac`` and ``sleep`` (the sleep speed; None = the scene's) and the
    speed times ``speed_factor``; ``max_time`` is the time at the base speed (a slower punch
    gets longer)."""
    import dataclasses

    from dem_core.punch import run_punch
    from dem_core.ridgefile import load_ridge
    ridge_params = scene.ridge
    if frac is not None:
        ridge_params = dataclasses.replace(ridge_params, frac=float(frac))
    if sleep is not None:
        ridge_params = dataclasses.replace(ridge_params, sleep_speed=float(sleep))
    punch = dataclasses.replace(scene.punch, speed=scene.punch.speed * speed_factor)
    scene = dataclasses.replace(scene, ridge=ridge_params, punch=punch)
    return run_punch(scene, load_ridge(ridge),
                     max_time=None if max_time is None else max_time / speed_factor)


def _record(kind, result, knob, value, wall) -> dict:
    """What a run file holds: the curve the errors are taken on and the run figures."""
    c = result.columns
    if kind == "ship":
        curve = {"time": c["time"].tolist(), "vx": c["vx"].tolist(),
                 "ridge_fx": c["ridge_fx"].tolist()}
        steps = int(c["dem_steps"][-1]) if len(c["dem_steps"]) else 0
        pieces = int(result.info.get("pieces") or 0)
    else:
        curve = {"depth": c["depth"].tolist(), "resistance": c["resistance"].tolist(),
                 "keel_depth": result.info["keel_depth"]}
        steps, pieces = int(result.info["steps"]), int(result.info["n_particles"])
    return dict(knob=knob, value=value, wall_s=_time.perf_counter() - wall, dem_steps=steps,
                pieces=pieces, curve=curve)


def _run_setting(scene_path: str, ridge: str | None, knob: str, value, max_time, fmus=None):
    """One run (in a worker process; ``fmus``: the FMUs built once by the study); returns its
    curve and figures. Ship: ``step`` = a Gauss–Seidel co-simulation at that step, ``coupling``
    = that coupling at BASE_STEP, ``frac`` = the monolithic run with that DEM step fraction."""
    from dem_core.scene import load_scene
    scene = load_scene(scene_path)
    wall = _time.perf_counter()
    if scene.kind == "ship":
        options = dict(step=BASE_STEP, coupling="gauss-seidel", frac=None, sleep=None)
        if value == "monolithic" or knob in ("frac", "sleep"):
            options["step"] = "monolithic"
        if knob in options and value != "monolithic":
            options[knob] = value
        result = _ship_run(scene, ridge, max_time=max_time, fmus=fmus, **options)
    else:
        result = _punch_run(scene, ridge, frac=value if knob == "frac" else None,
                            speed_factor=float(value) if knob == "speed" else 1.0,
                            max_time=max_time, sleep=value if knob == "sleep" else None)
    return _record(scene.kind, result, knob, value, wall)


def _run_combined(scene_path: str, ridge, choice: dict, max_time, fmus=None):
    """The combined setting: every knob at its recommended value (ship: a co-simulation at the
    chosen step and coupling with the chosen frac; punch: the chosen frac and speed)."""
    from dem_core.scene import load_scene
    scene = load_scene(scene_path)
    wall = _time.perf_counter()
    if scene.kind == "ship":
        result = _ship_run(scene, ridge, step=choice.get("step", BASE_STEP),
                           coupling=choice.get("coupling", "gauss-seidel"),
                           frac=choice.get("frac"), max_time=max_time, fmus=fmus,
                           sleep=choice.get("sleep"))
    else:
        result = _punch_run(scene, ridge, frac=choice.get("frac"),
                            speed_factor=float(choice.get("speed", 1.0)), max_time=max_time,
                            sleep=choice.get("sleep"))
    return _record(scene.kind, result, "combined", choice, wall)


def _errors(kind, run, reference) -> dict:
    c, r = run["curve"], reference["curve"]
    if kind == "ship":
        t = np.asarray(c["time"])
        vx = np.asarray(c["vx"])
        t_ref, vx_ref = np.asarray(r["time"]), np.asarray(r["vx"])
        arrival = abs(vx_ref[0]) or 1.0
        common = t <= t_ref[-1] + 1e-12
        rms = float(np.sqrt(np.mean((vx[common] - np.interp(t[common], t_ref, vx_ref)) ** 2)))
        def mean_force(time, force):  # time-weighted: the steps of a run may vary
            time, force = np.asarray(time), np.asarray(force)
            span = time[-1] - time[0]
            return float(np.trapezoid(force, time) / span) if span > 0 else float(force[0])
        f, f_ref = mean_force(t, c["ridge_fx"]), mean_force(t_ref, r["ridge_fx"])
        return dict(rms=rms / arrival,
                    min_speed=abs(float(vx.min()) - float(vx_ref.min())) / arrival,
                    min_time=abs(float(t[np.argmin(vx)]) - float(t_ref[np.argmin(vx_ref)])),
                    mean_force=abs(f - f_ref) / max(abs(f_ref), 1e-12))
    d, res = np.asarray(c["depth"]), np.asarray(c["resistance"])
    d_ref, res_ref = np.asarray(r["depth"]), np.asarray(r["resistance"])
    order = np.argsort(d_ref)
    peak_ref = float(res_ref.max()) or 1.0
    inside = (d >= d_ref.min()) & (d <= d_ref.max())
    rms = float(np.sqrt(np.mean((res[inside] - np.interp(d[inside], d_ref[order],
                                                          res_ref[order])) ** 2)))

    def plateau(depth, resistance, keel):
        below = depth > keel
        return float(np.mean(resistance[below])) if below.any() else float("nan")
    p, p_ref = plateau(d, res, c["keel_depth"]), plateau(d_ref, res_ref, r["keel_depth"])
    return dict(rms=rms / peak_ref, peak=abs(float(res.max()) - peak_ref) / peak_ref,
                plateau=abs(p - p_ref) / abs(p_ref) if math.isfinite(p_ref) and p_ref else
                float("nan"))


def _atomic_json(path: Path, data) -> None:
    from dem_core.atomic import atomic_path
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data))


#: Fresh worker processes (a forked child of a process whose OpenMP threads ran can hang).
_SPAWN = multiprocessing.get_context("spawn")


def _worker_init():
    os.environ["NUMBA_NUM_THREADS"] = "1"


def run_study(scene_path, ridge, outdir, *, tolerance: float = 0.01, knobs=None,
              max_time=None, workers: int | None = None, progress=None) -> dict:
    """Run (or resume) the study; returns {"rows": [...], "recommendation": {...}}."""
    from dem_core.scene import load_scene
    scene_path = Path(scene_path).resolve()
    scene = load_scene(scene_path)
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"--tolerance: must be > 0, got {tolerance}")
    settings = plan_study(scene, knobs)
    outdir = Path(outdir)
    runs_dir = outdir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    ridge = str(Path(ridge).resolve()) if ridge is not None else None
    unique = {(s.knob if s.value != "monolithic" else "*", s.value): s for s in settings}
    todo = [s for s in unique.values()
            if not (runs_dir / f"{_file_key(s)}.json").exists()]
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
    fmus = None
    if scene.kind == "ship" and "ridge_contact" in scene.effects:
        # built once here, loaded by every co-simulated run (a worker only extracts them)
        from cosim.ship_run import build_ship_fmus
        fmus = {k: str(v) for k, v in build_ship_fmus(scene, Path(ridge), outdir / "fmus").items()}
    ran = 0
    if todo:
        with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                 mp_context=_SPAWN) as pool:
            futures = {pool.submit(_run_setting, str(scene_path), ridge, s.knob, s.value,
                                   max_time, fmus): s for s in todo}
            for future in as_completed(futures):
                s = futures[future]
                run = future.result()
                _atomic_json(runs_dir / f"{_file_key(s)}.json", run)
                ran += 1
                if progress is not None:
                    progress(ran, len(todo), s)
    rows = _table(scene.kind, settings, runs_dir)
    _write_csv(outdir / "study.csv", scene.kind, rows)
    for knob in dict.fromkeys(s.knob for s in settings):
        _plot_knob(outdir / f"{knob}.png", scene.kind, [r for r in rows if r["knob"] == knob],
                   knob, tolerance)
    recommendation = _recommend(scene.kind, rows, tolerance)
    combined = None
    choice = {k: _parse_value(v["value"]) for k, v in recommendation.items() if v is not None}
    if choice:
        key = "combined=" + ",".join(f"{k}:{v}" for k, v in sorted(choice.items()))
        path = runs_dir / f"{key}.json"
        if path.exists():
            run = json.loads(path.read_text())
        else:
            with ProcessPoolExecutor(max_workers=1, initializer=_worker_init,
                                     mp_context=_SPAWN) as pool:
                run = pool.submit(_run_combined, str(scene_path), ridge, choice,
                                  max_time, fmus).result()
            _atomic_json(path, run)
        # against the finest run of all: the reference of the frac knob when it was swept
        reference_setting = (Setting("frac", KNOBS[scene.kind]["frac"][-1])
                             if "frac" in choice or scene.kind == "punch" else
                             Setting("step", "monolithic"))
        ref_file = runs_dir / f"{_file_key(reference_setting)}.json"
        if not ref_file.exists():
            ref_file = runs_dir / f"{_file_key(Setting('step', 'monolithic'))}.json"
        if ref_file.exists():
            errors = _errors(scene.kind, run, json.loads(ref_file.read_text()))
            combined = dict(choice=choice, wall_s=run["wall_s"], errors=errors,
                            reference=reference_setting.key)
    return dict(rows=rows, recommendation=recommendation, combined=combined, ran=ran,
                planned=len(unique))


def _parse_value(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def _file_key(s: Setting) -> str:
    return "reference=monolithic" if s.value == "monolithic" else s.key


def _table(kind, settings, runs_dir) -> list[dict]:
    runs = {s.key: json.loads((runs_dir / f"{_file_key(s)}.json").read_text()) for s in settings}
    rows = []
    for s in settings:
        knob_values = [v for v in KNOBS[kind][s.knob]]
        reference = runs[Setting(s.knob, knob_values[-1]).key]
        run = runs[s.key]
        row = dict(knob=s.knob, value=str(s.value), wall_s=run["wall_s"],
                   dem_steps=run["dem_steps"], pieces=run["pieces"],
                   reference=str(knob_values[-1]))
        row.update(_errors(kind, run, reference))
        rows.append(row)
    return rows


def _write_csv(path, kind, rows) -> None:
    from dem_core.atomic import atomic_path
    columns = ["knob", "value", "wall_s", *ERRORS[kind], "dem_steps", "pieces", "reference"]
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=columns)
            writer.writeheader()
            for row in rows:
                writer.writerow({k: row[k] for k in columns})


def pareto_front(walls, errors) -> list[int]:
    """Indices of the runs no other run beats in both wall time and error."""
    front = []
    for i, (w, e) in enumerate(zip(walls, errors)):
        if not any((w2 <= w and e2 <= e) and (w2 < w or e2 < e)
                   for j, (w2, e2) in enumerate(zip(walls, errors)) if j != i):
            front.append(i)
    return front


def _plot_knob(path, kind, rows, knob, tolerance) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dem_core.atomic import atomic_path
    error = ERRORS[kind][0]
    shown = [r for r in rows if r["value"] != r["reference"]]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    walls = [r["wall_s"] for r in shown]
    errs = [max(r[error], 1e-16) for r in shown]
    ax.loglog(walls, errs, "o")
    for r, w, e in zip(shown, walls, errs):
        ax.annotate(r["value"], (w, e), textcoords="offset points", xytext=(4, 4), fontsize=8)
    front = sorted(pareto_front(walls, errs), key=lambda i: walls[i])
    if front:
        ax.loglog([walls[i] for i in front], [errs[i] for i in front], "-", color="C1",
                  label="Pareto front")
    ax.axhline(tolerance, color="grey", ls="--", label=f"tolerance {tolerance:g}")
    ref = rows[0]["reference"] if rows else ""
    from matplotlib.ticker import NullFormatter, ScalarFormatter
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel(f"{error} error vs {knob} = {ref}")
    ax.set_title(f"accuracy knob: {knob}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def _recommend(kind, rows, tolerance) -> dict:
    """Per knob: the cheapest setting (not the reference) whose first error meets the
    tolerance; None when none does."""
    error = ERRORS[kind][0]
    out = {}
    for knob in dict.fromkeys(r["knob"] for r in rows):
        candidates = [r for r in rows if r["knob"] == knob and r["value"] != r["reference"]
                      and r[error] <= tolerance]
        best = min(candidates, key=lambda r: r["wall_s"]) if candidates else None
        out[knob] = None if best is None else dict(value=best["value"], wall_s=best["wall_s"],
                                                    error=best[error])
    return out
