"""Ensembles and parameter sweeps on Dask (``ridge sweep``).

A sweep file (TOML) names a base scene, the scene fields to vary, the kind of run and the outputs
to collect::

    [sweep]
    name = "punch_small_seeds"            # label of the sweep (outputs, plots)
    base_scene = "punch_small.toml"       # relative to the sweep file
    kind = "punch"                        # "punch" = build + punch; "ship" = build + ship
    outputs = ["resistance_curve", "peak_resistance", "plateau_resistance"]   # default: all
    # orientation = "aligned"             # ridge build: "aligned" (default) or "random"
    # zip = [["ship.initial_velocity", "ship.propeller.self_propulsion_speed"]]
    # kind = "ship" only: mode = "monolithic" | "cosim" | "osp", step = 0.05 (s; default: the
    # runner's), coupling = "gauss-seidel" | "jacobi"
    # design = "product"                  # default; "one_at_a_time": see below
    # frac = 0.3, sleep_speed = 0.003, contact_reuse = 0.05   # the runs' accuracy knobs
    # ridge_file = "../ridges/x.npz"      # a built ridge for the tasks of its ridge input

    [parameters]                          # any scene field by its dotted name
    "scene.seed" = { start = 0, stop = 7 }            # integers 0..7 (step 1)
    "punch.speed" = [0.03, 0.05]                      # a list of values
    "ridge.void_fraction" = { start = 0.4, stop = 0.6, num = 3 }   # 0.4, 0.5, 0.6
    "ridge.keel_height" = { start = 0.2, stop = 0.3, step = 0.05 } # 0.2, 0.25, 0.3
    "creation.max_time" = 20.0                        # one value: a fixed override

Tasks are the cartesian product of the parameters (in file order), except that the names in one
``zip`` group vary together (equal lengths). With ``design = "one_at_a_time"`` they are instead one
base run (every parameter at the base scene's value) and, for each parameter of two or more
values, one task per value with that parameter alone changed and every other field at the base
scene's value: 1 + the sum of the value counts (a listed value equal to the base scene's is the
base run, not a second task); a parameter of one value is a fixed override of every task, the
base run included; ``zip`` is refused there. Its summary is the tornado chart
(:func:`ridge_studies.summary.tornado_rows`: ``tornado.csv``, ``tornado.md``, ``tornado.png``). The
[sweep] knobs ``frac`` (0 < F <= 1), ``sleep_speed`` (m/s, 0..1) and ``contact_reuse`` (0..1) are
the runs' accuracy knobs, as ``ridge punch/ship --frac/--sleep-speed/--contact-reuse``: they apply
to every run and not to the ridge builds (a ``ridge.frac`` parameter would build the ridges at that
step too). ``ridge_file``: a built ridge file (relative to the sweep file) used, copied into
``ridges/``, for the tasks whose ridge input is the one in its metadata (the scene settings it was
built from and its orientation); the sweep is refused when it is no task's, naming the fields that
differ. Every task's scene is the base scene with its values
set; all of them are validated (:func:`dem_core.config.scene.parse_scene`) when the file is loaded, so a
bad sweep stops before any task starts, with a :class:`SweepError` (a ValueError) naming the
field. A vec3 field takes a list of ``[x, y, z]`` values. Path values (hull folders, curve files)
are resolved against the sweep file's folder, those of the base scene against its own folder.

Output folder DIR (it must be visible at the same path to every worker: a local folder for a
``LocalCluster``, a shared file system for workers on other machines):

- ``plan.json``, ``sweep.toml`` — the resolved tasks and a copy of the sweep file;
- ``ridges/seed=S__HASH.npz`` — one ridge per distinct ridge input (the [scene] seed, gravity and
  effects, [water], [ridge], [creation] and the orientation): tasks that differ only in punch or
  ship fields share it, and it is built once;
- ``runs/NAME__HASH/`` — one folder per task, renamed into place when complete (atomic):
  ``result.npz`` (the run's columns), ``result.json`` (parameters, collected outputs, run
  figures), ``scene.toml`` (the scene it ran, absolute paths; ``ridge punch runs/X/scene.toml
  --ridge ridges/Y.npz`` writes the same CSV again), and ``punch.csv`` or ``ship.csv``. NAME reads the varied
  parameters (``seed=3_speed=0.05``); HASH is a short sha256 of the resolved scene and run
  options, so a result is reused only by the very same task;
- ``logs/HOST-PID.log`` — one line per task start and end, per worker process;
- ``summary.csv``, ``bands.csv``, ``runs.csv``, ``summary.png`` — :mod:`ridge_studies.summary`
  (design one_at_a_time: ``runs.csv``, ``tornado.csv``, ``tornado.md``, ``tornado.png``).

A rerun skips the tasks whose folder exists (and the ridges that exist), so an interrupted sweep
resumes where it stopped. A killed worker loses only its running task: Dask reschedules it, and
results already written stay. The tasks run as :class:`ridge_studies.tasks.RunTask` on an executor of
:mod:`ridge_studies.executors` (Dask; ``serial=True``: this process), the same ones the accuracy study
uses; what is the sweep's own here is the plan (grid expansion, one-at-a-time design, task keys)
and, in :mod:`ridge_studies.summary`, the summary. Each task is seeded by its own scene
(``scene.seed``), never by the worker, so the results do not depend on the number of workers.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
import shutil
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from dem_core.config.scene import ENGINE_SETTINGS, SceneError, check_engine_settings
from ridge_studies.summary import summarize as write_summary
from ridge_studies.sweep_files import (OUTPUTS, SEED_FIELD, SweepError, collect_outputs,  # noqa: F401
                                       read_events, result_problem, ridge_path, run_dir, scene_toml,
                                       task_done)
from ridge_studies.executors import DaskExecutor, SchedulerError, SerialExecutor, ridges_to_build
from ridge_studies.sweep_files import SweepRecord
from ridge_studies.sweep_files import one_line as _one_line
from ridge_studies.tasks import RidgeBuild, RunSettings, RunTask, SceneSource

__all__ = ["KINDS", "OUTPUTS", "SweepError", "Sweep", "SweepReport", "Task", "load_sweep",
           "read_events", "result_problem", "run_sweep", "scene_toml",
           "task_done"]


KINDS = ("punch", "ship")
SHIP_MODES = ("monolithic", "cosim", "osp")
COUPLINGS = ("gauss-seidel", "jacobi")
ORIENTATIONS = ("aligned", "random")
_FIXED_FIELDS = ("scene.name", "scene.kind", "scene.description")   # not variable
_SWEEP_KEYS = ("name", "base_scene", "kind", "outputs", "orientation", "zip", "mode", "step",
               "coupling", "design", "frac", "sleep_speed", "contact_reuse", "ridge_file")
DESIGNS = ("product", "one_at_a_time")
_RANGE_KEYS = ("start", "stop", "num", "step")
_MAX_TASKS = 100_000


@dataclass(frozen=True)
class Task:
    """One run of the sweep: its parameter values, the resolved scene (TOML data) and keys."""

    key: str                    # folder name under runs/: NAME__HASH
    name: str                   # readable part: seed=3_speed=0.05
    params: dict                # dotted field -> value (all parameters, varied or not)
    scene_data: dict            # the resolved scene as TOML data (absolute paths)
    ridge_key: str              # file stem under ridges/
    seed: int
    varies: str | None = None   # design one_at_a_time: the parameter this task varies (None:
    #                             the base run)

    def ridge_build(self, sweep: "Sweep") -> RidgeBuild:
        """The ridge this task runs on, built once for every task of its key."""
        return RidgeBuild(key=self.ridge_key, scene=SceneSource(self.scene_data), seed=self.seed,
                          orientation=sweep.orientation, log=True)

    def run_task(self, sweep: "Sweep") -> RunTask:
        """The task as the executors run it (:mod:`ridge_studies.tasks`): its scene, ridge and run
        settings, its folder under runs/ as the record; the HASH of its key the fingerprint."""
        run = sweep.run
        settings = {k: run[k] for k in ENGINE_SETTINGS if run.get(k) is not None}
        if sweep.kind == "ship":
            settings.update(mode=run["mode"], step=run["step"], coupling=run["coupling"])
        return RunTask(key=self.key, kind=sweep.kind, scene=SceneSource(self.scene_data),
                       ridge=self.ridge_build(sweep), settings=RunSettings(**settings),
                       record=SweepRecord(name=self.name, sweep=sweep.name, run=dict(run),
                                          params=self.params),
                       fingerprint=self.key.rsplit("__", 1)[-1])


@dataclass(frozen=True)
class Sweep:
    name: str
    kind: str
    base_scene: Path
    source: Path | None
    run: dict                   # ship: mode, step, coupling; punch: {}
    orientation: str
    outputs: tuple
    parameters: dict            # dotted field -> list of values (file order)
    varied: tuple               # the parameters with more than one value
    zip_groups: tuple
    tasks: tuple
    text: str = ""              # the sweep file as written
    design: str = "product"     # "product" (with the zip groups) or "one_at_a_time"
    ridge_file: Path | None = None      # [sweep] ridge_file: used for the tasks of its ridge
    ridge_file_key: str | None = None   # ... whose ridge key is this one
    base_values: dict = field(default_factory=dict)   # one_at_a_time: varied field -> the
    #                                                   base scene's value

    @property
    def ridge_keys(self) -> list:
        return list(dict.fromkeys(t.ridge_key for t in self.tasks))

    def plan(self) -> dict:
        plan = dict(format="ice-ridge-dem sweep plan", version=1, name=self.name, kind=self.kind,
                    base_scene=str(self.base_scene), run=self.run, orientation=self.orientation,
                    outputs=list(self.outputs), parameters=self.parameters,
                    varied=list(self.varied), zip=[list(g) for g in self.zip_groups],
                    tasks=[dict(key=t.key, name=t.name, params=t.params, ridge=t.ridge_key)
                           for t in self.tasks])
        if self.ridge_file is not None:
            plan["ridge_file"] = dict(path=str(self.ridge_file), ridge=self.ridge_file_key)
        if self.design != "product":    # product plans stay as they were
            plan["design"] = self.design
            plan["base_values"] = self.base_values
            for entry, t in zip(plan["tasks"], self.tasks):
                entry["varies"] = t.varies
        return plan


# --------------------------------------------------------------------------------------------
# Loading and validating a sweep file
# --------------------------------------------------------------------------------------------
def _scene_specs() -> dict:
    import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
    from dem_core.config.scene import SCENE_FIELDS
    return {spec.path: spec for spec in SCENE_FIELDS}


def _type_name(value) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array",
            dict: "table"}.get(type(value), type(value).__name__)


def _unknown_parameter(path: str, specs: dict) -> SweepError:
    section = path.rsplit(".", 1)[0] if "." in path else path
    known = [p for p in specs if p.rsplit(".", 1)[0] == section]
    if known:
        hint = f"[{section}] has: " + ", ".join(p.rsplit(".", 1)[1] for p in known)
    else:
        sections = ", ".join(dict.fromkeys(p.rsplit(".", 1)[0] for p in specs))
        hint = f"a scene field is SECTION.KEY with SECTION one of {sections}"
    return SweepError(f"parameters.{path}: unknown scene field; {hint}")


def _flatten_parameters(table: dict, specs: dict, prefix: str = "") -> dict:
    """{dotted field: raw value spec}; accepts quoted dotted keys and nested tables."""
    out = {}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if path in specs:
            if path in out:
                raise SweepError(f"parameters.{path}: given twice")
            out[path] = value
        elif isinstance(value, dict) and any(p.startswith(path + ".") for p in specs):
            for sub, val in _flatten_parameters(value, specs, path + ".").items():
                if sub in out:
                    raise SweepError(f"parameters.{sub}: given twice")
                out[sub] = val
        else:
            raise _unknown_parameter(path, specs)
    return out


def _clean_float(x: float) -> float:
    """12 significant digits: 0.1 + 2 * 0.05 is written 0.2, not 0.30000000000000004."""
    return float(f"{x:.12g}")


def _range_values(path: str, spec, table: dict) -> list:
    where = f"parameters.{path}"
    for k in table:
        if k not in _RANGE_KEYS:
            raise SweepError(f"{where}: unknown range key {k!r}; a range is {{ start, stop, num }}"
                             f" or {{ start, stop, step }}")
    if spec.kind not in ("float", "int"):
        raise SweepError(f"{where}: a range needs a numeric field ({spec.kind} field); give a "
                         f"list of values")
    for k in ("start", "stop"):
        if k not in table:
            raise SweepError(f"{where}: bad range: missing {k!r}")
    if "num" in table and "step" in table:
        raise SweepError(f"{where}: bad range: give num or step, not both")
    for k, v in table.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SweepError(f"{where}: bad range: {k} must be a finite number, got "
                             f"{_type_name(v)} {v!r}")
    start, stop = table["start"], table["stop"]
    if stop < start:
        raise SweepError(f"{where}: bad range: stop {stop!r} < start {start!r}")
    if "num" in table:
        num = table["num"]
        if not isinstance(num, int) or num < 1:
            raise SweepError(f"{where}: bad range: num must be an integer >= 1, got {num!r}")
        if num == 1 and stop != start:
            raise SweepError(f"{where}: bad range: num = 1 needs start == stop")
        if num > _MAX_TASKS:
            raise SweepError(f"{where}: bad range: num {num} > {_MAX_TASKS}")
        values = [start + (stop - start) * i / (num - 1) for i in range(num)] if num > 1 \
            else [start]
        if spec.kind == "int":
            if not all(float(v).is_integer() for v in values):
                raise SweepError(f"{where}: bad range: an integer field needs integer values; "
                                 f"{start}..{stop} in {num} does not give them (use step)")
            return [int(round(v)) for v in values]
        return [_clean_float(float(v)) for v in values]
    step = table.get("step", 1 if spec.kind == "int" else None)
    if step is None:
        raise SweepError(f"{where}: bad range: a float range needs num or step")
    if step <= 0:
        raise SweepError(f"{where}: bad range: step must be > 0, got {step!r}")
    if spec.kind == "int" and not all(isinstance(table.get(k, 1), int) for k in
                                      ("start", "stop", "step")):
        raise SweepError(f"{where}: bad range: an integer field needs integer start, stop and "
                         f"step")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > _MAX_TASKS:
        raise SweepError(f"{where}: bad range: {count} values > {_MAX_TASKS}")
    if spec.kind == "int":
        return [int(start + i * step) for i in range(count)]
    return [_clean_float(start + i * step) for i in range(count)]


def _values(path: str, spec, raw) -> list:
    where = f"parameters.{path}"
    if isinstance(raw, dict):
        values = _range_values(path, spec, raw)
    elif spec.kind == "vec3":
        if not (isinstance(raw, list) and raw and all(isinstance(v, list) for v in raw)):
            raise SweepError(f"{where}: a vec3 field takes a list of [x, y, z] values, got "
                             f"{_type_name(raw)} {raw!r}")
        values = list(raw)
    elif isinstance(raw, list):
        if not raw:
            raise SweepError(f"{where}: empty list of values")
        values = list(raw)
    else:
        values = [raw]
    seen = set()        # a set: a list made the check O(n^2), 76 s for 99 999 values
    for v in values:
        key = _hashable(v)
        if key in seen:
            raise SweepError(f"{where}: value {v!r} listed twice")
        seen.add(key)
    return values


def _hashable(value):
    """A set key equal where the values compare equal (lists as tuples, tables as items)."""
    if isinstance(value, list):
        return ("list", tuple(_hashable(v) for v in value))
    if isinstance(value, dict):
        return ("dict", tuple(sorted((k, _hashable(v)) for k, v in value.items())))
    return value


def _resolve_path_value(value, base: Path, where: str):
    if isinstance(value, str) and value != "default":
        from dem_core.engine.errors import expand_user
        try:
            p = expand_user(value)
        except ValueError as exc:
            raise SweepError(f"{where}: {exc}") from None
        return str(p if p.is_absolute() else (base / p).resolve())
    return value


def _set_field(data: dict, path: str, value) -> None:
    section, name = path.rsplit(".", 1)
    table = data
    for part in section.split("."):
        table = table.setdefault(part, {})
        if not isinstance(table, dict):
            raise SweepError(f"sweep.base_scene: [{section}] is not a table")
    table[name] = value


def _get_table(data: dict, section: str):
    table = data
    for part in section.split("."):
        if not isinstance(table, dict) or part not in table:
            return None
        table = table[part]
    return table if isinstance(table, dict) else None


def _absolute_paths(data: dict, specs: dict, base: Path) -> None:
    """Path fields of the base scene resolved against its folder (a task's scene.toml lives
    elsewhere)."""
    for path, spec in specs.items():
        if spec.kind != "path":
            continue
        section, name = path.rsplit(".", 1)
        table = _get_table(data, section)
        if table is not None and name in table:
            table[name] = _resolve_path_value(table[name], base, f"sweep.base_scene {path}")


def _digest(obj) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def _scene_identity(scene) -> dict:
    d = scene.to_dict()
    d.pop("source", None)
    d["scene"] = {k: v for k, v in d["scene"].items() if k not in ("name", "description")}
    return d


def _ridge_identity(scene, orientation: str) -> dict:
    d = scene.to_dict()
    info = d["scene"]
    return dict(scene=dict(seed=info["seed"], gravity=info["gravity"], effects=info["effects"]),
                water=d["water"], ridge=d["ridge"], creation=d["creation"],
                orientation=orientation)


def _short(value) -> str:
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float):
        text = f"{value:g}"
    elif isinstance(value, list):
        text = "_".join(_short(v) for v in value)
    else:
        text = str(value)
    return re.sub(r"[^A-Za-z0-9.+-]", "-", text)


def _labels(names) -> dict:
    """Readable label per dotted name: the last part, or more where two would clash."""
    labels = {}
    for n in names:
        parts = n.split(".")
        for k in range(1, len(parts) + 1):
            label = ".".join(parts[-k:])
            if sum(1 for m in names if m.split(".")[-k:] == parts[-k:]) == 1:
                break
        labels[n] = label
    return labels


def load_sweep(path, *, allow_large: bool = False) -> Sweep:
    """Read and validate a sweep file; resolves and validates every task's scene. A plan of
    more than :data:`dem_core.engine.limits.MAX_TASKS` tasks is refused (RunLimitError, before any
    scene is resolved) unless ``allow_large``."""
    path = Path(path)
    if not path.is_file():
        from dem_core.engine.errors import not_a_file
        raise SweepError(f"sweep file {str(path)!r}: {not_a_file(path)}")
    from dem_core.engine.errors import nesting_error, too_deep
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"sweep file {str(path)!r}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise SweepError(f"sweep file {str(path)!r}: not UTF-8 text: {exc}") from None
    except RecursionError:
        raise SweepError(too_deep(f"sweep file {str(path)!r}")) from None
    deep = nesting_error(data)
    if deep:
        raise SweepError(f"sweep file {str(path)!r}: {deep}; a sweep file nests at most a few "
                         f"levels")
    try:
        return parse_sweep(data, base_dir=path.resolve().parent, source=path.resolve(),
                           text=text, allow_large=allow_large)
    except SweepError as exc:
        raise SweepError(f"sweep file {str(path)!r}: {exc}") from None


def _sweep_string(sw: dict, key: str, default=None, choices=None) -> str:
    """sweep.<key> as a non-empty string (one of ``choices`` when given)."""
    value = sw.get(key, default)
    if value is None:
        raise SweepError(f"sweep.{key}: missing" + (f"; one of {', '.join(choices)}"
                                                    if choices else ""))
    if not isinstance(value, str) or not value.strip():
        raise SweepError(f"sweep.{key}: expected a non-empty string, got "
                         f"{_type_name(value)} {value!r}")
    if choices and value not in choices:
        raise SweepError(f"sweep.{key}: {value!r}; expected one of "
                         + ", ".join(repr(c) for c in choices))
    return value


def _sweep_section(data: dict) -> dict:
    """The [sweep] table, its keys checked (and no section but [sweep] and [parameters])."""
    for section in data:
        if section not in ("sweep", "parameters"):
            raise SweepError(f"[{section}]: unknown section; a sweep file has [sweep] and "
                             f"[parameters]")
    sw = data.get("sweep")
    if not isinstance(sw, dict):
        raise SweepError("[sweep]: missing section (needs at least base_scene and kind)")
    for key in sw:
        if key not in _SWEEP_KEYS:
            raise SweepError(f"sweep.{key}: unknown key; [sweep] accepts: "
                             + ", ".join(_SWEEP_KEYS))
    return sw


def _base_scene(sw: dict, kind: str, base_dir: Path):
    """(path, scene data, parsed scene) of sweep.base_scene, which must be a ``kind`` scene."""
    from dem_core.engine.errors import expand_user
    import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
    from dem_core.config.scene import SceneError, parse_scene, read_scene_data

    base_text = _sweep_string(sw, "base_scene")
    try:
        base = expand_user(base_text)
    except ValueError as exc:
        raise SweepError(f"sweep.base_scene: {exc}") from None
    base = base if base.is_absolute() else base_dir / base
    if not base.is_file():
        raise SweepError(f"sweep.base_scene: {base_text!r} does not exist (looked for {base})")
    base = base.resolve()
    try:
        base_data = read_scene_data(base)
    except SceneError as exc:
        raise SweepError(f"sweep.base_scene: {base_text!r} is not a valid TOML scene: "
                         f"{exc}") from None
    try:
        base_scene = parse_scene(copy.deepcopy(base_data), base_dir=base.parent, source=base)
    except SceneError as exc:
        raise SweepError(f"sweep.base_scene: {base_text!r}: {exc}") from None
    if base_scene.kind != kind:
        raise SweepError(f"sweep.kind: {kind!r} needs a {kind} scene; sweep.base_scene "
                         f"{base_text!r} has scene.kind = {base_scene.kind!r}")
    return base, base_data, base_scene


def _run_settings(sw: dict, kind: str) -> dict:
    """The runs' settings: a ship's mode, step and coupling, and the accuracy knobs given."""
    run = {}
    if kind == "ship":
        run["mode"] = _sweep_string(sw, "mode", default="monolithic", choices=SHIP_MODES)
        step = sw.get("step")
        if step is not None and (isinstance(step, bool) or not isinstance(step, (int, float))
                                 or not math.isfinite(step) or step <= 0):
            raise SweepError(f"sweep.step: communication step must be a number > 0 s, got "
                             f"{_type_name(step)} {step!r}")
        run["step"] = None if step is None else float(step)
        run["coupling"] = _sweep_string(sw, "coupling", default="gauss-seidel",
                                        choices=COUPLINGS)
    else:
        for key in ("mode", "step", "coupling"):
            if key in sw:
                raise SweepError(f"sweep.{key}: only for kind = 'ship'")
    # the engine settings of `ridge punch/ship --frac/--sleep-speed/--contact-reuse`, checked by
    # their [ridge] field specs, applied to the runs (not the ridge builds); in run only when
    # given, so the task keys of sweeps without them stay as they were
    for knob in ENGINE_SETTINGS:
        if knob not in sw:
            continue
        try:
            run.update(check_engine_settings(**{knob: sw[knob]}))
        except SceneError as error:  # the [ridge] field's message, named as the sweep key
            raise SweepError(f"sweep.{knob}: {error.detail} ({error.description})") from None
    return run


def _outputs(sw: dict, kind: str) -> list:
    """sweep.outputs (default: every output of the kind), checked."""
    known = OUTPUTS[kind]
    outputs = sw.get("outputs", list(known))
    if not (isinstance(outputs, list) and outputs and all(isinstance(o, str) for o in outputs)):
        raise SweepError(f"sweep.outputs: expected a non-empty list of names from "
                         f"{', '.join(known)}, got {_type_name(outputs)} {outputs!r}")
    for o in outputs:
        if o not in known:
            raise SweepError(f"sweep.outputs: unknown output {o!r} for kind = {kind!r}; "
                             f"known: {', '.join(known)}")
    if len(set(outputs)) != len(outputs):
        raise SweepError("sweep.outputs: an output is listed twice")
    return outputs


def _parameter_values(data: dict, specs: dict, base_dir: Path) -> dict:
    """{dotted field: list of values} of the [parameters] table, in file order."""
    table = data.get("parameters", {})
    if not isinstance(table, dict):
        raise SweepError(f"[parameters]: must be a table, got {_type_name(table)}")
    raw = _flatten_parameters(table, specs)
    parameters = {}
    for p, value in raw.items():
        if p in _FIXED_FIELDS:
            raise SweepError(f"parameters.{p}: cannot be varied (the sweep sets it)")
        values = _values(p, specs[p], value)
        if specs[p].kind == "path":
            values = [_resolve_path_value(v, base_dir, f"parameters.{p}") for v in values]
        parameters[p] = values
    return parameters


def _zip_axes(sw: dict, design: str, parameters: dict):
    """(sweep.zip groups, axes): each axis a tuple of the parameters varying together (a zip
    group, or one parameter alone), in file order."""
    zip_raw = sw.get("zip", [])
    if design == "one_at_a_time" and "zip" in sw:
        raise SweepError("sweep.zip: not with design = 'one_at_a_time' (each parameter varies "
                         "alone while the others keep the base scene's values)")
    if not (isinstance(zip_raw, list) and all(isinstance(g, list) and g and
                                              all(isinstance(n, str) for n in g)
                                              for g in zip_raw)):
        raise SweepError(f"sweep.zip: expected a list of lists of parameter names, got "
                         f"{zip_raw!r}")
    grouped = {}
    for g in zip_raw:
        for n in g:
            if n not in parameters:
                raise SweepError(f"sweep.zip: {n!r} is not in [parameters]")
            if n in grouped:
                raise SweepError(f"sweep.zip: {n!r} is in two groups")
            grouped[n] = tuple(g)
        lengths = {n: len(parameters[n]) for n in g}
        if len(set(lengths.values())) != 1:
            raise SweepError("sweep.zip: the parameters of a group need equal numbers of "
                             "values; got " + ", ".join(f"{n}: {k}" for n, k in lengths.items()))
    axes = []           # each axis: tuple of names varying together
    for p in parameters:
        if p in grouped:
            if grouped[p][0] == p:
                axes.append(grouped[p])
        else:
            axes.append((p,))
    return zip_raw, axes


def _check_task_count(design: str, parameters: dict, axes: list, varied: tuple,
                      allow_large: bool) -> None:
    """Refuses a plan of more tasks than one sweep holds, or than the limit without
    ``allow_large``."""
    if design == "one_at_a_time":
        if not varied:
            raise SweepError("sweep.design: 'one_at_a_time' needs at least one parameter with "
                             "two or more values in [parameters] (one value is a fixed "
                             "override of every task)")
        count = 1 + sum(len(parameters[p]) for p in varied)
        what = "[parameters]: the base run and each varied parameter's values"
    else:
        count = 1
        for axis in axes:
            count *= len(parameters[axis[0]])
        what = "[parameters]: the product of the parameters' values"
    if count > _MAX_TASKS:
        raise SweepError(f"{what}: {count:,} tasks, more than one sweep holds ({_MAX_TASKS:,}, "
                         "a hard limit that --allow-large does not lift): split it into sweep "
                         "files of fewer values")
    from dem_core.engine.limits import check_tasks
    check_tasks(count, what, allow_large=allow_large,
                override="pass --allow-large (Python: allow_large=True) to run them all")


def _combinations(design: str, parameters: dict, axes: list, varied: tuple) -> list:
    """[(the parameter varied alone or None, {field: value})] of the tasks, in plan order."""
    fixed = {p: parameters[p][0] for p in parameters if p not in varied}
    if design == "one_at_a_time":
        # the base run (every parameter at the base scene's value, the fixed overrides set),
        # then each varied parameter alone over its values
        combos = [(None, dict(fixed))]
        for p in varied:
            combos += [(p, {**fixed, p: v}) for v in parameters[p]]
    else:
        combos = []
        for combo in itertools.product(*[range(len(parameters[a[0]])) for a in axes]):
            params = {}
            for axis, i in zip(axes, combo):
                for p in axis:
                    params[p] = parameters[p][i]
            combos.append((None, {p: params[p] for p in parameters}))     # file order
    return combos


def _task_scene(scene_data: dict, params: dict, varied: tuple, readable: str, base: Path):
    """The parsed scene of one task, a scene error reported against its parameters."""
    import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
    from dem_core.config.scene import SceneError, parse_scene
    try:
        return parse_scene(copy.deepcopy(scene_data), base_dir=base.parent)
    except SceneError as exc:
        message = str(exc)
        bad = message.split(":", 1)[0]
        if bad in params:
            raise SweepError(f"parameters.{bad} = {params[bad]!r}: {message}") from None
        at = (", ".join(f"{p} = {params[p]!r}" for p in varied if p in params)
              or "the base scene")
        raise SweepError(f"task {readable} ({at}): {message}") from None


def _tasks(plan: dict, combos: list, base: Path, base_data: dict, base_scene):
    """(tasks, base values): one :class:`Task` per combination (a one-at-a-time value equal to
    the base scene's is the base run, not a task of its own); the base values {varied field:
    value} of a one-at-a-time design. plan: kind, run, orientation, design, parameters, varied
    and labels of the sweep."""
    kind, run, orientation = plan["kind"], plan["run"], plan["orientation"]
    design, parameters, varied, labels = (plan["design"], plan["parameters"], plan["varied"],
                                          plan["labels"])
    tasks = []
    keys = set()
    base_values = {}
    base_digest = None
    for varies, params in combos:
        if design == "one_at_a_time":
            readable = "base" if varies is None else f"{labels[varies]}={_short(params[varies])}"
        else:
            readable = "_".join(f"{labels[p]}={_short(params[p])}" for p in varied) or "base"
        readable = readable[:80]
        scene_data = copy.deepcopy(base_data)
        for p, v in params.items():
            _set_field(scene_data, p, v)
        scene_data.setdefault("scene", {})["name"] = (
            base_scene.name if readable == "base" else f"{base_scene.name}_{readable}")
        scene = _task_scene(scene_data, params, varied, readable, base)
        identity = _scene_identity(scene)
        digest = _digest(dict(kind=kind, run=run, orientation=orientation, scene=identity))
        if design == "one_at_a_time":
            if varies is None:
                base_digest = digest
                resolved = json.loads(json.dumps(scene.to_dict(), default=str))
                for p in varied:
                    base_values[p] = _dotted(resolved, p)
                # the base run holds every parameter at its base value
                params = {**{p: base_values[p] for p in varied}, **params}
            else:
                if digest == base_digest:     # this value is the base scene's: the base run
                    continue
                params = {**{q: base_values[q] for q in varied}, **params}
            params = {p: params[p] for p in parameters}                   # file order
        key = f"{readable}__{digest}"
        if key in keys:     # cannot happen with distinct values; guards the hash
            raise SweepError(f"[parameters]: two tasks resolve to the same scene ({readable})")
        keys.add(key)
        ridge_key = f"seed={scene.seed}__{_digest(_ridge_identity(scene, orientation))}"
        tasks.append(Task(key=key, name=readable, params=params, scene_data=scene_data,
                          ridge_key=ridge_key, seed=scene.seed, varies=varies))
    return tasks, base_values


def parse_sweep(data: dict, base_dir: Path, source: Path | None = None, text: str = "", *,
                allow_large: bool = False) -> Sweep:
    """Validate a sweep given as parsed TOML data (see :func:`load_sweep`)."""
    sw = _sweep_section(data)
    kind = _sweep_string(sw, "kind", choices=KINDS)
    base, base_data, base_scene = _base_scene(sw, kind, base_dir)
    name = _sweep_string(sw, "name", default=base_scene.name)
    orientation = _sweep_string(sw, "orientation", default="aligned", choices=ORIENTATIONS)
    run = _run_settings(sw, kind)
    design = _sweep_string(sw, "design", default="product", choices=DESIGNS)
    outputs = _outputs(sw, kind)

    specs = _scene_specs()
    parameters = _parameter_values(data, specs, base_dir)
    zip_raw, axes = _zip_axes(sw, design, parameters)
    varied = tuple(p for p in parameters if len(parameters[p]) > 1)
    _check_task_count(design, parameters, axes, varied, allow_large)
    labels = _labels(varied)

    _absolute_paths(base_data, specs, base.parent)
    combos = _combinations(design, parameters, axes, varied)
    plan = dict(kind=kind, run=run, orientation=orientation, design=design,
                parameters=parameters, varied=varied, labels=labels)
    tasks, base_values = _tasks(plan, combos, base, base_data, base_scene)
    ridge_file = ridge_file_key = None
    if "ridge_file" in sw:
        ridge_file, ridge_file_key = _given_ridge(_sweep_string(sw, "ridge_file"), base_dir,
                                                  tasks, orientation)
    return Sweep(name=name, kind=kind, base_scene=base, source=source, run=run,
                 orientation=orientation, outputs=tuple(outputs), parameters=parameters,
                 varied=varied, zip_groups=tuple(tuple(g) for g in zip_raw),
                 tasks=tuple(tasks), text=text, design=design, base_values=base_values,
                 ridge_file=ridge_file, ridge_file_key=ridge_file_key)


def _ridge_inputs(settings: dict, orientation) -> dict:
    """{dotted field: value} of a ridge input (as :func:`_ridge_identity`), from scene data."""
    flat = {}
    info = settings.get("scene") or {}
    for k in ("seed", "gravity", "effects"):
        if k in info:
            flat[f"scene.{k}"] = info[k]
    for section in ("water", "ridge", "creation"):
        for k, v in (settings.get(section) or {}).items():
            flat[f"{section}.{k}"] = v
    flat["orientation"] = orientation
    return flat


def _given_ridge(text: str, base_dir: Path, tasks, orientation) -> tuple:
    """(path, ridge key) of [sweep] ridge_file: a built ridge file used instead of building the
    ridge of the tasks whose ridge input is the file's (its metadata: the scene settings it was
    built from and the orientation); SweepError when it is no task's."""
    from dem_core.io.ridgefile import RidgeFileError, load_ridge
    import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
    from dem_core.config.scene import parse_scene
    path = Path(_resolve_path_value(text, base_dir, "sweep.ridge_file"))
    if not path.is_file():
        raise SweepError(f"sweep.ridge_file: {text!r} does not exist (looked for {path})")
    try:
        meta = load_ridge(path).metadata
    except (RidgeFileError, OSError, ValueError) as exc:
        raise SweepError(f"sweep.ridge_file: {text!r}: {_one_line(exc)}") from None
    stored = meta.get("scene_settings")
    if not isinstance(stored, dict):
        raise SweepError(f"sweep.ridge_file: {text!r} holds no scene settings in its metadata, "
                         f"so its ridge input cannot be checked; build the ridges in the sweep")
    made = meta.get("creation") if isinstance(meta.get("creation"), dict) else {}
    theirs = _ridge_inputs(stored, made.get("orientation", "aligned"))
    first = None
    for t in tasks:
        scene = parse_scene(copy.deepcopy(t.scene_data))
        mine = _ridge_inputs(json.loads(json.dumps(scene.to_dict(), default=str)), orientation)
        differ = sorted(k for k in mine if k in theirs and mine[k] != theirs[k])
        if not differ:
            return path, t.ridge_key
        if first is None:
            first = (t.name, differ, mine)
    name, differ, mine = first
    shown = "; ".join(f"{k} = {theirs[k]!r} there, {mine[k]!r} here" for k in differ[:4])
    more = f" (and {len(differ) - 4} more)" if len(differ) > 4 else ""
    raise SweepError(f"sweep.ridge_file: {text!r} was built for another ridge input than any "
                     f"task's (task {name}: {shown}{more})")


def _dotted(data: dict, path: str):
    """The value at a dotted field of scene data (None where a section or field is absent)."""
    value = data
    for part in path.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value

# --------------------------------------------------------------------------------------------
# Running a sweep
# --------------------------------------------------------------------------------------------
@dataclass
class SweepReport:
    tasks: int = 0
    skipped: int = 0            # already done before this run
    ran: int = 0
    failed: dict = field(default_factory=dict)   # key -> one-line error
    ridges_submitted: int = 0
    #: ridge key -> (simulated s, keel depth m, target m) of each ridge whose creation stopped at
    #: creation.max_time before the planes reversed (short of its target; a warning)
    short_ridges: dict = field(default_factory=dict)
    wall_time: float = 0.0
    dashboard: str | None = None
    summary: object = None


def _atomic_text(path: Path, text: str) -> None:
    from dem_core.io.atomic import atomic_path
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def remove_stale_temporaries(outdir) -> list:
    """Remove what killed tasks left half-written (runs/.tmp-*, ridges/.*.npz); a sweep folder
    is used by one sweep at a time, so none of them belongs to a live task here."""
    outdir = Path(outdir)
    gone = []
    for pattern in ("runs/.tmp-*", "ridges/.*.npz"):
        for p in outdir.glob(pattern):
            shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
            gone.append(p)
    return gone


def check_outdir(sweep: Sweep, outdir) -> Path:
    """Refuse a DIR that is a file, holds another kind of sweep, or holds other files; writes
    nothing."""
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise SweepError(f"-o/--output: {str(outdir)!r} exists and is not a folder")
    plan_file = outdir / "plan.json"
    if plan_file.is_file():
        try:
            old = json.loads(plan_file.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError):
            old = None
        if not isinstance(old, dict) or old.get("kind") != sweep.kind:
            raise SweepError(f"-o/--output: {str(outdir)!r} holds another sweep "
                             f"(kind {old.get('kind') if isinstance(old, dict) else '?'!r}); "
                             f"use a new folder")
    elif outdir.is_dir() and any(p.name not in (".", "..") for p in outdir.iterdir()):
        raise SweepError(f"-o/--output: {str(outdir)!r} is not empty and holds no sweep "
                         f"(plan.json); use a new folder")
    return outdir


def prepare_outdir(sweep: Sweep, outdir) -> Path:
    """Create DIR and write plan.json / sweep.toml (:func:`check_outdir` first)."""
    outdir = check_outdir(sweep, outdir)
    plan_file = outdir / "plan.json"
    outdir.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(outdir)
    if sweep.ridge_file is not None:    # [sweep] ridge_file: its tasks' ridge, not built
        given = ridge_path(outdir, sweep.ridge_file_key)
        if not given.is_file():
            given.parent.mkdir(parents=True, exist_ok=True)
            from dem_core.io.atomic import atomic_path
            with atomic_path(given) as tmp:
                shutil.copyfile(sweep.ridge_file, tmp)
    from dem_core.io.atomic import json_clean
    _atomic_text(plan_file, json.dumps(json_clean(sweep.plan()), indent=1))
    _atomic_text(outdir / "sweep.toml", sweep.text or "")
    return outdir


class _TaskProgress:
    """Bar over tasks with ETA (tqdm on a terminal; a line per finished task otherwise)."""

    def __init__(self, total: int, done: int, *, quiet: bool, stream=None, desc="sweep"):
        self.stream = sys.stderr if stream is None else stream
        self.total, self.done0, self.quiet, self.desc = total, done, quiet, desc
        self.count = 0
        self.failed = 0
        self.start = _time.perf_counter()
        isatty = getattr(self.stream, "isatty", None)
        self.bar = None
        if not quiet and isatty and isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=total, initial=0, desc=desc, unit="task", file=self.stream,
                            dynamic_ncols=True)

    def update(self, key: str, ok: bool) -> None:
        self.count += 1
        self.failed += 0 if ok else 1
        if self.bar is not None:
            self.bar.update(1)
            if self.failed:
                self.bar.set_postfix_str(f"{self.failed} failed")
        elif not self.quiet:
            elapsed = _time.perf_counter() - self.start
            left = (self.total - self.count) * elapsed / self.count
            print(f"{self.desc}: {self.count}/{self.total} tasks ({self.done0} done before)"
                  f"{f', {self.failed} failed' if self.failed else ''}, {elapsed:.0f} s, "
                  f"ETA {_hms(left)} - {'done' if ok else 'FAILED'} {key}",
                  file=self.stream, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _hms(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"



def run_sweep(sweep: Sweep, outdir, *, scheduler: str | None = None, workers: int | None = None,
              numba_threads: int = 1, serial: bool = False, quiet: bool = False,
              stream=None, on_result=None, summarize: bool = True,
              dashboard_address: str | None = ":8787",
              allow_large: bool = False) -> SweepReport:
    """Run the tasks of ``sweep`` not yet done in ``outdir``; write the summary at the end.

    scheduler: address of a running Dask scheduler (``tcp://host:8786``); None starts a
    LocalCluster of ``workers`` processes (default: the cores of this machine), one Dask thread
    and ``numba_threads`` numba threads each. serial: run the same task functions one after the
    other in this process, without Dask (reference runs and debugging). on_result: callable
    (report dict) called in this process after each finished task. Failed tasks are listed in
    the report (their folders are not written; a rerun tries them again). More local workers,
    or numba threads, than :data:`dem_core.engine.limits.MAX_WORKERS_PER_CORE` x the cores (each, and
    their product) are refused (RunLimitError) unless ``allow_large``.
    """
    stream = sys.stderr if stream is None else stream
    wall0 = _time.perf_counter()
    if not serial and scheduler is None:
        from dem_core.engine.limits import check_workers
        check_workers(workers, numba_threads, names=("workers", "numba_threads"),
                      allow_large=allow_large)
    outdir = check_outdir(sweep, outdir)
    report = SweepReport(tasks=len(sweep.tasks))
    todo = [t for t in sweep.tasks if not task_done(outdir, t.key)]
    report.skipped = len(sweep.tasks) - len(todo)
    damaged = {t.key: result_problem(outdir, t.key) for t in todo}
    if any(damaged.values()):
        import warnings
        for key, problem in damaged.items():
            if problem:
                warnings.warn(f"task {key}: {problem}; the task runs again", stacklevel=2)
    say = (lambda msg: None) if quiet else (lambda msg: print(msg, file=stream, flush=True))
    say(f"sweep {sweep.name}: {len(sweep.tasks)} tasks ({report.skipped} done before), "
        f"{len(sweep.ridge_keys)} ridges; results in {outdir}")
    if todo and sweep.kind == "ship":
        import importlib.util
        if importlib.util.find_spec("ridge_cosim") is None or \
                importlib.util.find_spec("ridge_cosim.ship_run") is None:
            raise SweepError("sweep.kind = 'ship': needs ridge_cosim.ship_run (run_ship), which this "
                             "installation lacks; no task was started")
    executor = SerialExecutor() if serial or not todo else DaskExecutor(
        scheduler, workers, numba_threads, dashboard_address, say)
    try:
        with executor:      # connect (or start the cluster) before writing anything
            prepare_outdir(sweep, outdir)
            if todo:
                _run_tasks(executor, sweep, outdir, todo, report,
                           _TaskProgress(len(todo), report.skipped, quiet=quiet, stream=stream),
                           on_result)
            else:
                say("nothing to run: every task is done")
    except SchedulerError as exc:
        raise SweepError(str(exc)) from None
    remove_stale_temporaries(outdir)
    report.short_ridges = short_ridges(sweep, outdir)
    if report.short_ridges:
        import warnings
        n = len(report.short_ridges)
        key, (t, got, want) = next(iter(report.short_ridges.items()))
        warnings.warn(
            f"{n} of {len(sweep.ridge_keys)} ridges of the sweep ended short of their target: "
            f"their creation stopped at creation.max_time before the planes had reversed (as "
            f"`ridge build` warns without --allow-short), e.g. {key}: stopped at {t:.4g} s, "
            f"keel depth {got:.4g} m against {want:.4g} m ({100 * (got - want) / want:+.1f} %); "
            f"the runs on them use those ridges; raise creation.max_time for full ridges",
            stacklevel=2)
    report.wall_time = _time.perf_counter() - wall0
    if summarize:
        report.summary = write_summary(outdir)
    return report


def short_ridges(sweep: Sweep, outdir) -> dict:
    """{ridge key: (simulated s, keel depth m, target m)} of the sweep's ridges in ``outdir``
    whose creation ended at creation.max_time before the planes reversed (their metadata)."""
    from dem_core.io.ridgefile import RidgeFileError, load_ridge
    found = {}
    for key in sweep.ridge_keys:
        path = ridge_path(Path(outdir), key)
        if not path.is_file():
            continue
        try:
            stats = load_ridge(path).metadata.get("creation")
        except (RidgeFileError, OSError):
            continue
        if isinstance(stats, dict) and stats.get("terminated_by", "reversal") != "reversal":
            try:
                found[key] = (float(stats.get("simulated_time", math.nan)),
                              float(stats.get("keel_depth", math.nan)),
                              float(stats.get("target_keel_depth", math.nan)))
            except (TypeError, ValueError):
                found[key] = (math.nan, math.nan, math.nan)
    return found


def _finish(report, bar, key, result, error, on_result):
    if error is None:
        report.ran += 1 if result.get("status") == "ran" else 0
        bar.update(key, True)
    else:
        report.failed[key] = _one_line(error)
        bar.update(key, False)
    if on_result is not None:
        on_result(dict(key=key, result=result, error=report.failed.get(key)))


def _run_tasks(executor, sweep, outdir, todo, report, bar, on_result):
    """The tasks ``todo`` on ``executor``, each reported to ``report``, ``bar`` and
    ``on_result`` as it finishes."""
    tasks = [t.run_task(sweep) for t in todo]
    report.ridges_submitted = len(ridges_to_build(tasks, outdir))
    try:
        executor.run(tasks, outdir,
                     lambda task, result, error: _finish(report, bar, task.key, result, error,
                                                         on_result))
    finally:
        bar.close()
