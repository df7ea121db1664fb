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
* ``sleep`` — the sleep speed (m/s, :mod:`dem_core.engine.sleep`) of the monolithic run; reference: 0
  (sleeping off, every piece simulated at every step);
* ``reuse`` — the contact reuse tolerance (``ridge.contact_reuse``,
  :func:`dem_core.engine.forces.pair_contact_reuse_kernel`) of the monolithic run; reference: 0 (every
  touching pair intersected exactly at every step);
* ``shape``, ``thickness`` — ridge knobs, below (monolithic runs).

punch scenes (errors of the force–depth curve against the reference run):

* ``frac``, ``sleep``, ``reuse`` — as above; ``speed`` — punch speed x 2, x 1, x 0.5 (the slowest is the
  reference); ``shape``, ``thickness`` — ridge knobs.

Ridge knobs change the rubble, so each of their settings gets its own ridge, built by the study
(:func:`dem_core.ridge.builder.build_ridge` on the scene with that setting, as ``ridge build``
does, the scene's seed and creation) into ``ridges/<knob>=<value>.npz``; every other knob runs
on the study's ``ridge`` (``--ridge``).

* ``shape`` — ``box`` against ``polygon`` (the reference). The box pieces are made as large as
  the polygon pieces on average: the box's mean plan area L x W is the polygon pieces' mean
  plan area (the mean volume / thickness of 20 000 sampled pieces, fixed seed), and L / W is
  the ratio of the polygons' mean AABB length to width (beta means). The box's ±50 / 10 / 5 %
  variations are symmetric and independent, so the mean box volume L x W x T equals the mean
  polygon volume: the same solid volume takes about the same number of pieces, and the
  comparison is shape against shape at equal piece count and size (see :func:`matched_box`).
* ``thickness`` — the rubble thickness as a factor of the scene's, 1.5, 1.25, 1 (the reference:
  the scene's own thickness). The piece count goes as 1 / thickness (the keel's solid volume is
  fixed by the profile and void fraction); the reference is the scene's own because the
  thickness is a property of the ice the scene describes (Tables 8 and 10): thicker rubble is a
  cheaper, coarser stand-in for it (fewer pieces, a longer time step), thinner rubble would be
  another ice, and dearer. The level ice keeps the scene's thickness.

A ridge knob's error includes the sample-to-sample spread: another ridge is another random
sample of pieces and paths, even at the reference setting (seed sweep of punch_small: the peak's
coefficient of variation is 0.25), so only an error well above that spread is the knob's.

Runs that are the same run (the same options after the scene's values are filled in) are made
once and shared: on a ship scene ``sleep`` 0 and ``frac`` = the scene's frac are the monolithic
reference, ``coupling`` gauss-seidel is ``step`` 0.01 s; on a punch scene ``frac`` = the
scene's, ``speed`` x 1 and ``sleep`` 0 are one run; ``shape`` polygon and ``thickness`` 1 share
one ridge and run (``ridges/reference=scene.npz``) when the scene's rubble is polygon.

Errors. Ship: ``rms`` = RMS of vx(t) − vx_ref(t) over the common times / the arrival speed;
``min_speed`` = |min vx − min vx_ref| / arrival speed; ``min_time`` = |t(min vx) − t_ref| s;
``mean_force`` = |time-mean ridge fx − ref| / |ref|. Punch: ``rms`` = RMS of the resistance − the
reference resistance at the same depths / the reference peak; ``peak`` and ``plateau`` =
relative differences of the peak and plateau (mean resistance once the base is below the keel).
The first error named is the one ``--tolerance`` applies to.

Outputs in DIR: ``fmus/`` (ship scenes with co-simulated runs: the FMUs, built once),
``ridges/<knob>=<value>.npz`` (the ridge knobs' ridges, each written atomically once it is
built, its build time in its metadata; a rerun reuses them), ``runs/<knob>=<value>.json`` (one
per distinct run, written atomically as each finishes; a rerun skips them, so an interrupted
study resumes), ``study.csv`` (one row per setting: knob, value, wall_s, the errors, DEM steps,
pieces, build_s = the wall time of building that setting's ridge, empty for the knobs run on the
given ridge, ridge_ended_by = how that ridge's creation ended: ``reversal`` as planned,
``max_time`` when creation.max_time stopped it short of its target profile, which the CLI
reports in a warning line), ``<knob>.png`` (error against wall time, log axes, the Pareto front marked), and
the printed recommendation: per knob the cheapest setting (by run wall time; a ridge is built
once for many runs) whose error meets the tolerance, and the combined setting of those, run and
measured (on a ridge built with the chosen shape and thickness when those are not the scene's;
when the combined setting is one of the settings' runs, a single knob chosen, that run's record
is its record, the run not made twice).

Runs go in parallel over ``workers`` processes (default: the machine's cores), each with
NUMBA_NUM_THREADS = 1: each setting is a :class:`ridge_studies.tasks.RunTask` on an executor of
:mod:`ridge_studies.executors` (the sweeps' tasks and executors), the ridge knobs' ridges builds of
their own that their runs wait for. What is the study's own here: the knob plan, the errors, the
Pareto front and the recommendation. A run file holds its task's fingerprint (a digest of the
scene, the ridge and the run settings, --max-time included): a rerun reuses a run file only for
the very same run (one written before fingerprints always), and makes the others again.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ridge_studies.executors import ProcessPoolExecutor
from ridge_studies.tasks import RidgeBuild, RunSettings, RunTask, SceneSource, digest

__all__ = ["KNOBS", "RIDGE_KNOBS", "Setting", "matched_box", "plan_study", "punch_errors",
           "punch_plateau", "run_study"]

#: knob -> (scene kinds, values coarse -> fine; the last is the reference)
KNOBS = {
    "ship": {
        "step": [0.04, 0.02, 0.01, 0.005, "monolithic"],
        "coupling": ["jacobi", "jacobi+extrapolation", "gauss-seidel", "error-controlled",
                     "monolithic"],
        "frac": [0.2, 0.1, 0.05],
        "sleep": [0.01, 0.003, 0.001, 0.0],
        "reuse": [0.2, 0.05, 0.01, 0.0],
        "shape": ["box", "polygon"],
        "thickness": [1.5, 1.25, 1.0],
    },
    "punch": {
        "frac": [0.2, 0.1, 0.05],
        "speed": [2.0, 1.0, 0.5],
        "sleep": [0.01, 0.003, 0.001, 0.0],
        "reuse": [0.2, 0.05, 0.01, 0.0],
        "shape": ["box", "polygon"],
        "thickness": [1.5, 1.25, 1.0],
    },
}
#: Knobs that change the ridge (each setting is run on a ridge built for it).
RIDGE_KNOBS = ("shape", "thickness")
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
    """The settings of the study: every value of every chosen knob, one row each (settings
    that are the same run share its file, :func:`run_files`)."""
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


#: Polygon pieces sampled to size the boxes of the shape knob (standard error of their mean
#: volume 0.4 %; the 2000 of Scene.mean_piece_volume would miss it by a few per cent).
MATCH_SAMPLE = 20000
MATCH_SEED = 20260101


def matched_box(scene) -> tuple[float, float]:
    """(box_length, box_width) m of box pieces as large as the scene's polygon pieces: L x W =
    the polygons' mean plan area (the mean volume / thickness of MATCH_SAMPLE polygon pieces of
    :func:`dem_core.generate_rubble`, fixed seed: the same boxes on every call), L / W = mean
    AABB length / mean AABB width (the beta means of :data:`dem_core.rubble.shapes.DEFAULT_PARAMS`).
    The box variations are symmetric and independent, so the mean box volume L x W x T is the
    mean polygon volume."""
    from dem_core.rubble.shapes import DEFAULT_PARAMS, generate_rubble
    t = scene.ridge.rubble_thickness
    area = float(np.mean(generate_rubble(MATCH_SAMPLE, t, shape="polygon",
                                         seed=MATCH_SEED).volume)) / t
    (aw, bw), (al, bl) = DEFAULT_PARAMS["width_beta"], DEFAULT_PARAMS["length_beta"]
    ratio = (al / (al + bl)) / (aw / (aw + bw))
    width = math.sqrt(area / ratio)
    return ratio * width, width


def _ridge_overrides(scene, choice) -> dict:
    """The scene fields ({"ridge.name": value}) that the ridge-knob settings in ``choice``
    ({knob: value}) change; {} = the scene's own ridge."""
    r = scene.ridge
    out = {}
    if "shape" in choice:
        if choice["shape"] == "box":
            length, width = matched_box(scene)
            out.update({"ridge.rubble_shape": "box", "ridge.box_length": length,
                        "ridge.box_width": width})
        elif r.rubble_shape != "polygon":
            out["ridge.rubble_shape"] = "polygon"
    if "thickness" in choice and float(choice["thickness"]) != 1.0:
        out["ridge.rubble_thickness"] = float(choice["thickness"]) * r.rubble_thickness
    return out


def _changes_ridge(scene, knob, value) -> bool:
    """Whether ``knob = value`` gives another ridge than the scene's own (without sampling)."""
    if knob == "shape":
        return value == "box" or scene.ridge.rubble_shape != "polygon"
    return knob == "thickness" and float(value) != 1.0


def _ridge_key(scene, choice) -> str | None:
    """The ridge file name (no suffix) of the ridge-knob settings in ``choice``: None when
    ``choice`` has no ridge knob (the study's given ridge), "reference=scene" for the scene's own
    ridge built by the study, else "knob=value[,knob=value]"."""
    knobs = [k for k in RIDGE_KNOBS if k in choice]
    if not knobs:
        return None
    changed = [f"{k}={choice[k]}" for k in knobs if _changes_ridge(scene, k, choice[k])]
    return ",".join(changed) if changed else "reference=scene"


def _run_options(scene, knob, value) -> dict:
    """The run a setting stands for, with the scene's values filled in: ship {mode, step,
    coupling, frac, sleep, reuse, ridge}; punch {frac, speed, sleep, reuse, ridge}; ``ridge`` = the ridge key
    (None: the given ridge). Two settings with equal options are one run."""
    ridge = _ridge_key(scene, {knob: value}) if knob in RIDGE_KNOBS else None
    frac = float(value) if knob == "frac" else float(scene.ridge.frac)
    sleep = float(value) if knob == "sleep" else float(scene.ridge.sleep_speed)
    reuse = float(value) if knob == "reuse" else float(scene.ridge.contact_reuse)
    if scene.kind == "ship":
        cosim = knob in ("step", "coupling") and value != "monolithic"
        return dict(mode="cosim" if cosim else "monolithic",
                    step=(float(value) if knob == "step" else BASE_STEP) if cosim else None,
                    coupling=(value if knob == "coupling" else "gauss-seidel") if cosim else None,
                    frac=frac, sleep=sleep, reuse=reuse, ridge=ridge)
    return dict(frac=frac, speed=float(value) if knob == "speed" else 1.0, sleep=sleep,
                reuse=reuse, ridge=ridge)


def run_files(scene, settings) -> dict:
    """{setting: run file name (no suffix)}: settings that stand for the same run
    (:func:`_run_options`) share one file, named after the first of them in the order of
    :data:`KNOBS` whichever knobs are chosen (so a study of other knobs in the same folder
    finds it); the monolithic reference is "reference=monolithic"."""
    def spec(s):
        return tuple(sorted(_run_options(scene, s.knob, s.value).items()))
    first = {}
    for s in [Setting(k, v) for k, values in KNOBS[scene.kind].items() for v in values]:
        first.setdefault(spec(s), s)
    out = {}
    for s in settings:
        name = first.setdefault(spec(s), s)
        out[s] = "reference=monolithic" if name.value == "monolithic" else name.key
    return out


#: The coupling knob's values as run settings (:class:`ridge_studies.tasks.RunSettings`).
COUPLING_OPTIONS = {"gauss-seidel": {}, "jacobi": dict(coupling="jacobi"),
                    "jacobi+extrapolation": dict(coupling="jacobi", extrapolation=True),
                    "error-controlled": dict(tolerance=COUPLING_TOLERANCE)}


def _settings(kind, choice, knob, value, max_time) -> RunSettings:
    """The run of ``choice`` ({knob: value}; ``knob`` "combined" for the combined setting):
    ship: a co-simulation at the step and coupling of the step and coupling knobs (BASE_STEP
    and Gauss–Seidel where the combined setting does not choose them), every other knob a
    monolithic run; punch: the speed times the speed knob. ``frac``, ``sleep`` (the sleep
    speed) and ``reuse`` (the contact reuse tolerance) where chosen, else the scene's;
    ``max_time`` s (a punch: at the base speed; a slower punch gets longer)."""
    frac, sleep, reuse = (None if choice.get(k) is None else float(choice[k])
                          for k in ("frac", "sleep", "reuse"))
    knobs = dict(frac=frac, sleep_speed=sleep, contact_reuse=reuse, max_time=max_time)
    if kind == "punch":
        return RunSettings(speed_factor=float(choice.get("speed", 1.0)), **knobs)
    if knob == "combined":
        step, coupling = choice.get("step", BASE_STEP), choice.get("coupling", "gauss-seidel")
    else:  # one knob: a co-simulation for step and coupling, else monolithic
        cosim = knob in ("step", "coupling") and value != "monolithic"
        step = (value if knob == "step" else BASE_STEP) if cosim else "monolithic"
        coupling = value if knob == "coupling" and cosim else "gauss-seidel"
    if step == "monolithic" or coupling == "monolithic":
        return RunSettings(mode="monolithic", **knobs)
    return RunSettings(mode="cosim", step=float(step), **COUPLING_OPTIONS[coupling], **knobs)


@dataclass(frozen=True)
class StudyRecord:
    """A study run's record, DIR/runs/<task key>.json (written atomically by the worker as the
    run finishes): the curve the errors are taken on, the run figures (:func:`_record`), the
    ridge's build record for a ridge knob, and the task's fingerprint. A record is the task's
    when its fingerprint is the task's (records written before fingerprints: always)."""

    knob: str
    value: object

    @staticmethod
    def path(outdir, task) -> Path:
        return Path(outdir) / "runs" / f"{task.key}.json"

    def done(self, outdir, task) -> bool:
        path = self.path(outdir, task)
        if not path.is_file():
            return False
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            return False        # damaged: run again
        return isinstance(record, dict) and record.get("fingerprint",
                                                       task.fingerprint) == task.fingerprint

    def write(self, outdir, task, ran) -> dict:
        run = _record(task.kind, ran.result, self.knob, self.value, ran.run_started)
        build = ran.build
        if build is not None:
            run["build"] = {k: build[k] for k in ("build_s", "built", "pieces", "terminated_by")}
        run["fingerprint"] = task.fingerprint
        _atomic_json(self.path(outdir, task), run)
        return dict(key=task.key, status="ran", built=bool(build and build["built"]))


@dataclass
class _Study:
    """What every task of one study shares: the scene (parsed, and its file), the given ridge
    (None: none), the time cap, the output folder."""

    scene: object
    scene_path: Path
    ridge: str | None
    max_time: float | None
    outdir: Path
    overrides: dict = field(default_factory=dict)   # ridge key -> its scene overrides (cache)
    planned: dict = field(default_factory=dict)     # fingerprint -> a planned run's task

    def task(self, key: str, choice: dict, knob: str, value) -> RunTask:
        """The task of ``choice`` recorded as runs/<key>.json: on the given ridge, or, with a
        ridge knob, on the ridge built for it (DIR/ridges/<ridge key>.npz, the scene with the
        knob's overrides, its build record in the file's metadata "study")."""
        scene, ridge = self.scene, self.ridge
        ridge_key = _ridge_key(scene, choice)
        if ridge_key is None:
            source = SceneSource.from_file(self.scene_path)
        else:
            if ridge_key not in self.overrides:
                self.overrides[ridge_key] = _ridge_overrides(
                    scene, {k: choice[k] for k in RIDGE_KNOBS if k in choice})
            overrides = self.overrides[ridge_key]
            source = SceneSource.from_file(self.scene_path, overrides)
            ridge = RidgeBuild(key=ridge_key, scene=source, record_as="study",
                               extra=dict(overrides=overrides))
        settings = _settings(scene.kind, choice, knob, value, self.max_time)
        if settings.mode != "monolithic" and ridge_key is not None:
            # the ridge FMU carries its ridge: the run builds the FMUs of its own
            settings = dataclasses.replace(settings, build_fmus=True)
        fingerprint = digest(dict(kind=scene.kind, scene=source.data,
                                  base_dir=str(source.base_dir), ridge=ridge_key or self.ridge,
                                  settings=settings.identity()))
        return RunTask(key=key, kind=scene.kind, scene=source, ridge=ridge, settings=settings,
                       record=StudyRecord(knob, value), fingerprint=fingerprint)


def _with_fmus(task: RunTask, fmus) -> RunTask:
    """``task`` with the given ridge's FMUs when it is a co-simulation on that ridge."""
    if task.settings.mode == "monolithic" or task.ridge_key is not None or not fmus:
        return task
    return dataclasses.replace(task, settings=dataclasses.replace(task.settings, fmus=fmus))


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
    return punch_errors(c, r)


def punch_errors(curve: dict, reference: dict) -> dict:
    """Errors of a punch curve against the reference curve, each a dict of ``depth`` (m),
    ``resistance`` (N) and ``keel_depth`` (m): ``rms`` = RMS of the resistance minus the
    reference's at the same depths (over the depths both reached) / the reference peak;
    ``peak`` and ``plateau`` = relative differences of the peak and of the plateau (the mean
    resistance once the base is below the keel; NaN when the reference has no such row)."""
    d, res = np.asarray(curve["depth"]), np.asarray(curve["resistance"])
    d_ref, res_ref = np.asarray(reference["depth"]), np.asarray(reference["resistance"])
    order = np.argsort(d_ref)
    peak_ref = float(res_ref.max()) or 1.0
    inside = (d >= d_ref.min()) & (d <= d_ref.max())
    rms = float(np.sqrt(np.mean((res[inside] - np.interp(d[inside], d_ref[order],
                                                          res_ref[order])) ** 2)))
    p, p_ref = (punch_plateau(d, res, curve["keel_depth"]),
                punch_plateau(d_ref, res_ref, reference["keel_depth"]))
    return dict(rms=rms / peak_ref, peak=abs(float(res.max()) - peak_ref) / peak_ref,
                plateau=abs(p - p_ref) / abs(p_ref) if math.isfinite(p_ref) and p_ref else
                float("nan"))


def punch_plateau(depth, resistance, keel_depth: float) -> float:
    """Mean resistance (N) of the rows with the base below the keel (NaN when there are none)."""
    below = np.asarray(depth) > keel_depth
    return float(np.mean(np.asarray(resistance)[below])) if below.any() else float("nan")


def _atomic_json(path: Path, data) -> None:
    from dem_core.io.atomic import atomic_path
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data))


def run_study(scene_path, ridge, outdir, *, tolerance: float = 0.01, knobs=None,
              max_time=None, workers: int | None = None, progress=None,
              activity=None, executor=None) -> dict:
    """Run (or resume) the study; returns {"rows": [...], "recommendation": {...}}.
    ``progress(done, total, setting)`` after each run; ``activity(event, key, ...)`` while
    the runs go: ("runs", None, total) first, then ("building", key) and ("built", key,
    build_s) around each ridge a run builds (the workers report them through a queue).
    ``executor``: where the runs go (:mod:`ridge_studies.executors`; default a process pool of
    ``workers`` processes, the machine's cores by default)."""
    import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
    from dem_core.config.scene import load_scene
    scene_path = Path(scene_path).resolve()
    scene = load_scene(scene_path)
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"--tolerance: must be > 0, got {tolerance}")
    settings = plan_study(scene, knobs)
    outdir = Path(outdir)
    runs_dir = outdir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    ridge = str(Path(ridge).resolve()) if ridge is not None else None
    study = _Study(scene, scene_path, ridge, max_time, outdir)
    files = run_files(scene, settings)
    unique = {}  # run file -> the first setting of the plan that it is
    for s in settings:
        unique.setdefault(files[s], s)
    fmus = {}

    def ship_fmus():
        """The FMUs of the given ridge, built once here when a co-simulated run needs them
        (a worker only extracts them)."""
        if not fmus and scene.kind == "ship" and "ridge_contact" in scene.effects:
            from ridge_cosim.ship_run import build_ship_fmus
            fmus.update({k: str(v) for k, v in
                         build_ship_fmus(scene, Path(ridge), outdir / "fmus").items()})
        return fmus or None
    executor = ProcessPoolExecutor(workers) if executor is None else executor
    with executor:
        ran, built = _run_planned(study, unique, executor, ship_fmus, progress, activity)
        rows = _table(scene.kind, settings, runs_dir, files)
        _write_csv(outdir / "study.csv", scene.kind, rows)
        for knob in dict.fromkeys(s.knob for s in settings):
            _plot_knob(outdir / f"{knob}.png", scene.kind,
                       [r for r in rows if r["knob"] == knob], knob, tolerance)
        recommendation = _recommend(scene.kind, rows, tolerance)
        choice = {k: _parse_value(v["value"]) for k, v in recommendation.items()
                  if v is not None}
        combined = (_run_combined(study, choice, executor, ship_fmus, activity, built)
                    if choice else None)
    short = sorted({f"{r['knob']}={r['value']}" for r in rows
                    if r["ridge_ended_by"] == "max_time"})
    return dict(rows=rows, recommendation=recommendation, combined=combined, ran=ran,
                planned=len(unique), built=built, short_ridges=short)


def _run_planned(study, unique, executor, ship_fmus, progress, activity) -> tuple:
    """Run the planned runs not recorded yet (``unique``: run file -> its first setting);
    returns (runs made, ridge keys built)."""
    tasks = [study.task(f, {s.knob: s.value}, s.knob, s.value) for f, s in unique.items()]
    study.planned = {t.fingerprint: t for t in tasks}
    todo = [t for t in tasks if not t.record.done(study.outdir, t)]
    if any(t.settings.mode == "cosim" for t in todo):
        todo = [_with_fmus(t, ship_fmus()) for t in todo]
    done, built = [0], []

    def finished(task, report, error):
        if error is not None:
            raise error
        done[0] += 1
        if report.get("built"):
            built.append(task.ridge_key)
        if progress is not None:
            progress(done[0], len(todo), unique[task.key])
    if activity is not None:
        activity("runs", None, len(todo))
    executor.run(todo, study.outdir, finished, activity)
    return done[0], built


def _run_combined(study, choice, executor, ship_fmus, activity, built) -> dict | None:
    """Run (or find) the combined setting ``choice`` and measure it against the finest run of
    all that was made: the reference of the frac knob, else (ship) the monolithic run, else the
    reference ridge's run of a chosen ridge knob; None when none of them was made."""
    scene = study.scene
    key = "combined=" + ",".join(f"{k}:{v}" for k, v in sorted(choice.items()))
    task = study.task(key, choice, "combined", choice)
    same = study.planned.get(task.fingerprint)
    if not task.record.done(study.outdir, task) and same is not None:
        # the combined setting is one of the planned runs (a single knob chosen): its record
        run = json.loads(StudyRecord.path(study.outdir, same).read_text())
        _atomic_json(StudyRecord.path(study.outdir, task),
                     dict(run, knob="combined", value=choice, fingerprint=task.fingerprint))
    elif not task.record.done(study.outdir, task):
        # the given ridge's FMUs, unless the choice runs on a ridge of its own (whose FMUs
        # the run builds)
        if scene.kind == "ship" and study.ridge is not None and task.ridge_key is None:
            task = _with_fmus(task, ship_fmus())

        def finished(task, report, error):
            if error is not None:
                raise error
            if report.get("built"):
                built.append(task.ridge_key)
        executor.run([task], study.outdir, finished, activity)
    run = json.loads(StudyRecord.path(study.outdir, task).read_text())
    kind = scene.kind
    candidates = ([Setting("frac", KNOBS[kind]["frac"][-1])]
                  if "frac" in choice or kind == "punch" else [])
    candidates += [Setting("step", "monolithic")] if kind == "ship" else []
    candidates += [Setting(k, KNOBS[kind][k][-1]) for k in RIDGE_KNOBS if k in choice]
    references = run_files(scene, candidates)
    runs_dir = study.outdir / "runs"
    found = [s for s in candidates if (runs_dir / f"{references[s]}.json").exists()]
    if not found:
        return None
    ref_file = runs_dir / f"{references[found[0]]}.json"
    errors = _errors(kind, run, json.loads(ref_file.read_text()))
    return dict(choice=choice, wall_s=run["wall_s"], errors=errors, reference=found[0].key)


def _parse_value(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def _table(kind, settings, runs_dir, files) -> list[dict]:
    runs = {s: json.loads((runs_dir / f"{files[s]}.json").read_text()) for s in settings}
    rows = []
    for s in settings:
        knob_values = [v for v in KNOBS[kind][s.knob]]
        reference = runs[Setting(s.knob, knob_values[-1])]
        run = runs[s]
        build = run.get("build")
        row = dict(knob=s.knob, value=str(s.value), wall_s=run["wall_s"],
                   dem_steps=run["dem_steps"], pieces=run["pieces"],
                   build_s=None if build is None else build["build_s"],
                   ridge_ended_by="" if build is None else build["terminated_by"],
                   reference=str(knob_values[-1]), run=files[s])
        row.update(_errors(kind, run, reference))
        rows.append(row)
    return rows


def _write_csv(path, kind, rows) -> None:
    from dem_core.io.atomic import atomic_path
    columns = ["knob", "value", "wall_s", *ERRORS[kind], "dem_steps", "pieces", "build_s",
               "ridge_ended_by", "reference", "run"]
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

    from dem_core.io.atomic import atomic_path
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
