"""One task of the accuracy study or of a sweep, and the functions that carry it out on a worker.

A :class:`RunTask` says what to run: a punch or a ship (``kind``) on a scene (:class:`SceneSource`,
TOML data and where its relative paths are read from), through a ridge (a ridge file, or a
:class:`RidgeBuild` that the executor builds once for every task of its key), with
:class:`RunSettings` (the accuracy knobs, the ship's mode, step and coupling, the punch's speed
factor, a time cap); where its record goes (``record``: an object of the study or the sweep with
``done(outdir, task)`` and ``write(outdir, task, run)``, the latter writing the record
atomically); and its ``fingerprint``, a digest of what the run depends on, so that a resumed
study or sweep reuses a record only for the very same task.

:func:`build_ridge_file` and :func:`execute` run on the workers of any executor
(:mod:`ridge_studies.executors`); they are module-level so they pickle by reference. A ridge build is
announced through :func:`note` as ("building", key) and ("built", key, build_s), which the
process-pool and serial executors hand to the caller (:func:`set_sink`).
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

from ridge_studies.sweep_files import check_visible, log_event, ridge_path

__all__ = ["RidgeBuild", "RunSettings", "RunTask", "SceneSource", "TaskRun", "build_ridge_file",
           "digest", "execute", "note", "run_scene", "set_sink"]

#: Where :func:`note` sends a worker's messages in this process (None: nobody listens).
_SINK = [None]


def set_sink(sink):
    """Send this process's :func:`note` messages to ``sink(message)``, a message a tuple
    (None: drop them); returns the sink it replaces."""
    previous, _SINK[0] = _SINK[0], sink
    return previous


def note(*message) -> None:
    """Tell the study's or sweep's caller what this worker is doing (a ridge build)."""
    if _SINK[0] is not None:
        _SINK[0](message)


def digest(obj) -> str:
    """A short sha256 of ``obj`` as canonical JSON (the fingerprint of a task)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


@dataclass(frozen=True)
class SceneSource:
    """A scene as TOML data: ``base_dir`` resolves its relative paths (None: they are absolute),
    ``source`` names the file it came from."""

    data: dict
    base_dir: Path | None = None
    source: Path | None = None

    @classmethod
    def from_file(cls, path, overrides: dict | None = None) -> "SceneSource":
        """The scene file with ``overrides`` ({"section.name": value}) set."""
        from dem_core.config.scene import read_scene_data
        path = Path(path).resolve()
        data = read_scene_data(path)    # SceneError for bad TOML, nesting, a missing file
        for name, value in (overrides or {}).items():
            section, key = name.split(".")
            data.setdefault(section, {})[key] = value
        return cls(data, path.parent, path)

    def load(self):
        """The parsed, validated scene (:func:`dem_core.config.scene.parse_scene`)."""
        import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
        from dem_core.config.scene import parse_scene
        return parse_scene(copy.deepcopy(self.data), base_dir=self.base_dir, source=self.source)


@dataclass(frozen=True)
class RidgeBuild:
    """A ridge to build into DIR/ridges/KEY.npz (:func:`build_ridge_file`), once for all the
    tasks of its key: from ``scene`` with ``seed`` and ``orientation`` (None: the scene's seed,
    the builder's orientation). ``record_as``: the metadata entry that holds the build record
    (build_s, pieces, terminated_by and ``extra``; None: the builder's metadata alone).
    ``log``: event lines in DIR/logs (:func:`ridge_studies.sweep_files.log_event`)."""

    key: str
    scene: SceneSource
    seed: int | None = None
    orientation: str | None = None
    record_as: str | None = None
    extra: dict = field(default_factory=dict)
    log: bool = False

    def path(self, outdir) -> Path:
        return ridge_path(outdir, self.key)

    def found(self, outdir) -> dict:
        """The record of the ridge already in DIR (built = False)."""
        path = self.path(outdir)
        record = dict(path=str(path), built=False)
        if self.record_as is not None:
            from dem_core.io.ridgefile import load_ridge
            record.update(load_ridge(path).metadata[self.record_as])
            record["built"] = False
        return record


@dataclass(frozen=True)
class RunSettings:
    """How a task runs, None = the scene's: the accuracy knobs ``frac``, ``sleep_speed``,
    ``contact_reuse``; a ship's ``mode``, communication ``step``, ``coupling``,
    ``extrapolation``, error-control ``tolerance``, prebuilt ``fmus`` (or ``build_fmus``: the
    FMUs of the task's ridge, built into DIR/fmus/<ridge stem>); a punch's ``speed_factor``;
    ``max_time`` s (a punch: at the base speed)."""

    frac: float | None = None
    sleep_speed: float | None = None
    contact_reuse: float | None = None
    mode: str = "monolithic"
    step: float | None = None
    coupling: str = "gauss-seidel"
    extrapolation: bool = False
    tolerance: float | None = None
    fmus: dict | None = None
    build_fmus: bool = False
    speed_factor: float = 1.0
    max_time: float | None = None

    def identity(self) -> dict:
        """What the run's result depends on (not where its FMUs lie)."""
        d = dataclasses.asdict(self)
        d.pop("fmus")
        d.pop("build_fmus")
        return d


@dataclass(frozen=True)
class RunTask:
    """One run: what (``kind``, ``scene``, ``ridge``, ``settings``), its record (``key`` names
    it; ``record`` writes it) and its ``fingerprint``. ``ridge``: a ridge file, a
    :class:`RidgeBuild`, or None (a scene without rubble)."""

    key: str
    kind: str
    scene: SceneSource
    ridge: RidgeBuild | str | None
    settings: RunSettings
    record: object
    fingerprint: str = ""

    @property
    def ridge_key(self) -> str | None:
        return self.ridge.key if isinstance(self.ridge, RidgeBuild) else None


@dataclass
class TaskRun:
    """What :func:`execute` hands a task's record writer."""

    result: object              # the run's dem_core.io.results.RunResult
    scene: object               # the scene that ran
    ridge: object               # RidgeData (None without one)
    ridge_file: str | None
    build: dict | None          # the ridge's build record (None: a given ridge file)
    started: float              # perf_counter at the task's start
    run_started: float          # perf_counter right before the run


def build_ridge_file(spec: RidgeBuild, outdir: str) -> dict:
    """Build the ridge of ``spec`` into DIR/ridges/KEY.npz (atomically) unless it is there;
    returns its record: path, built (whether this call built it) and, with ``record_as``,
    build_s, pieces, terminated_by."""
    outdir = Path(outdir)
    check_visible(outdir)
    path = spec.path(outdir)
    if path.is_file():
        if spec.log:
            log_event(outdir, "ridge-found", spec.key)
        return spec.found(outdir)
    if spec.log:
        log_event(outdir, "ridge-start", spec.key)
    from dem_core.ridge.builder import build_ridge
    from dem_core.io.ridgefile import save_ridge
    scene = spec.scene.load()
    options = {k: v for k, v in (("seed", spec.seed), ("orientation", spec.orientation))
               if v is not None}
    note("building", spec.key)
    wall = _time.perf_counter()
    built = build_ridge(scene, **options)
    record = dict(build_s=_time.perf_counter() - wall, pieces=int(built.stats["n_particles"]),
                  terminated_by=str(built.stats["terminated_by"]), **spec.extra)
    metadata = built.metadata if spec.record_as is None else {**built.metadata,
                                                               spec.record_as: record}
    save_ridge(path, built.arrays, metadata)
    note("built", spec.key, record["build_s"])
    if spec.log:
        log_event(outdir, "ridge-done", spec.key)
    return dict(record, path=str(path), built=True)


def run_scene(kind: str, scene, ridge, settings: RunSettings, fmus=None):
    """The punch (dem_core.punch.run_punch) or ship run (ridge_cosim.ship_run.run_ship) of ``scene``
    through ``ridge`` (RidgeData) with ``settings``."""
    s = settings
    if kind == "punch":
        from dem_core.punch import run_punch
        from dem_core.config.scene import with_engine_settings
        # the engine settings as every run takes them: the scene's, checked by their specs
        scene = with_engine_settings(scene, frac=s.frac, sleep_speed=s.sleep_speed,
                                     contact_reuse=s.contact_reuse)
        if s.speed_factor != 1.0:
            scene = dataclasses.replace(scene, punch=dataclasses.replace(
                scene.punch, speed=scene.punch.speed * s.speed_factor))
        return run_punch(scene, ridge,
                         max_time=None if s.max_time is None else s.max_time / s.speed_factor)
    if kind != "ship":
        raise ValueError(f"kind: {kind!r}")
    try:
        from ridge_cosim.ship_run import run_ship
    except ImportError as exc:
        raise RuntimeError(f"kind = 'ship' needs ridge_cosim.ship_run on the worker: {exc}") from None
    return run_ship(scene, ridge, mode=s.mode, step=s.step, coupling=s.coupling,
                    extrapolation=s.extrapolation, tolerance=s.tolerance, max_time=s.max_time,
                    progress=None, fmus=fmus, frac=s.frac, sleep_speed=s.sleep_speed,
                    contact_reuse=s.contact_reuse)


def _task_ridge(task: RunTask, outdir: Path, built: dict | None) -> tuple:
    """(ridge file or None, build record or None) of ``task``: ``built`` as its ridge's build
    returned it, else the ridge already in DIR, or the given file."""
    if isinstance(task.ridge, RidgeBuild):
        record = built if built is not None else task.ridge.found(outdir)
        return record["path"], record
    return task.ridge, None


def execute(task: RunTask, outdir: str, built: dict | None = None) -> dict:
    """Run ``task`` and write its record (``task.record.write``, atomic); skipped when its
    record is done. ``built``: the record of its ridge's build (:func:`build_ridge_file`; None:
    the ridge is in DIR or given). Returns a small report (key, status "ran" or "found", and
    what the record writer adds)."""
    outdir = Path(outdir)
    check_visible(outdir)
    log = getattr(task.record, "log", False)
    if task.record.done(outdir, task):
        if log:
            log_event(outdir, "run-found", task.key)
        return dict(key=task.key, status="found")
    if log:
        log_event(outdir, "run-start", task.key)
    started = _time.perf_counter()
    scene = task.scene.load()
    ridge_file, build = _task_ridge(task, outdir, built)
    ridge = None
    if ridge_file is not None:
        from dem_core.io.ridgefile import load_ridge
        ridge = load_ridge(ridge_file)
    fmus = task.settings.fmus
    if task.settings.build_fmus and task.settings.mode != "monolithic":
        # the ridge FMU carries its ridge: the FMUs of this one
        from ridge_cosim.ship_run import build_ship_fmus
        fmus = {k: str(v) for k, v in build_ship_fmus(
            scene, Path(ridge_file), outdir / "fmus" / Path(ridge_file).stem).items()}
    run_started = _time.perf_counter()
    result = run_scene(task.kind, scene, ridge, task.settings, fmus)
    report = task.record.write(outdir, task, TaskRun(result, scene, ridge, ridge_file, build,
                                                     started, run_started))
    if log and report.get("status") == "ran":
        log_event(outdir, "run-done", task.key)
    return report
