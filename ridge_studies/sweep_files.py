"""The sweep folder as its tasks write it and its summary reads it (:mod:`ridge_studies.sweep`,
:mod:`ridge_studies.summary`): the outputs per kind, where a task's result and a ridge lie, whether a
result is usable, the scalar outputs of a run, the per-process event logs."""
from __future__ import annotations

import json
import math
import os
import shutil
import socket
import time as _time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["OUTPUTS", "SEED_FIELD", "SweepError", "SweepRecord", "check_visible",
           "collect_outputs", "log_event", "one_line", "read_events", "result_problem", "ridge_path", "run_dir",
           "scene_toml", "task_done"]


class SweepError(ValueError):
    """Invalid sweep file or output folder: one message naming the field."""


# outputs per kind: name -> (kind "curve"/"scalar", unit, description)
OUTPUTS = {
    "punch": {
        "resistance_curve": ("curve", "N", "ridge resistance -force_net against the depth of the "
                                           "punch base (m)"),
        "peak_resistance": ("scalar", "N", "largest ridge resistance of the run"),
        "peak_depth": ("scalar", "m", "depth of the punch base at the peak resistance"),
        "plateau_resistance": ("scalar", "N", "mean ridge resistance while the punch base is "
                                              "below the keel (depth >= the ridge's keel depth)"),
    },
    "ship": {
        "velocity_curve": ("curve", "m/s", "surge velocity vx against time (s)"),
        "min_speed": ("scalar", "m/s", "smallest surge velocity vx of the run"),
        "time_of_min_speed": ("scalar", "s", "time of the smallest surge velocity (its first "
                                             "row)"),
        "mean_speed": ("scalar", "m/s", "time mean of the surge velocity vx"),
    },
}
SEED_FIELD = "scene.seed"


def one_line(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".strip()
    return " ".join(text.split())[:500]


def scene_toml(data: dict, comment: str = "") -> str:
    """TOML text of scene data (:func:`dem_core.config.scene.scene_toml`; imported on use, so that
    loading this module stays free of the engine)."""
    from dem_core.config.scene import scene_toml as to_toml
    return to_toml(data, comment)


def log_event(outdir: Path, event: str, key: str) -> None:
    """One line per event in this process's own log (no two processes write one file)."""
    logs = outdir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    host = socket.gethostname()
    with open(logs / f"{host}-{os.getpid()}.log", "a", encoding="utf-8") as fh:
        fh.write(f"{_time.time():.6f} {event} {key}\n")


def read_events(outdir) -> list:
    """All task events of a sweep folder: (time, host-pid, event, key), in time order."""
    events = []
    logs = Path(outdir) / "logs"
    for f in sorted(logs.glob("*.log")) if logs.is_dir() else []:
        for line in f.read_text(encoding="utf-8").splitlines():
            parts = line.split(" ", 2)
            if len(parts) == 3:
                events.append((float(parts[0]), f.stem, parts[1], parts[2]))
    return sorted(events)


def check_visible(outdir: Path) -> None:
    if not outdir.is_dir():
        raise SweepError(f"output folder {str(outdir)!r} is not visible on worker "
                         f"{socket.gethostname()} (pid {os.getpid()}): DIR must be at the same "
                         f"path on every worker (a shared file system)")


def ridge_path(outdir, ridge_key: str) -> Path:
    return Path(outdir) / "ridges" / f"{ridge_key}.npz"


def run_dir(outdir, key: str) -> Path:
    return Path(outdir) / "runs" / key


def result_problem(outdir, key: str) -> str | None:
    """Why the task's result folder cannot be used, or None (a usable result, or none yet):
    ``result.json`` unreadable, not JSON, not a record, or an output that is not a number;
    ``result.npz`` unreadable. Such a task is not done: it runs again (a corrupt result.json
    made it count as done, and the summary fail on it, for good)."""
    folder = run_dir(outdir, key)
    path = folder / "result.json"
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        return f"{path} is damaged ({one_line(exc)})"
    if not isinstance(record, dict) or not isinstance(record.get("outputs"), dict):
        return f"{path} is damaged (not a result record with its outputs table)"
    for name, value in record["outputs"].items():
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
            return f"{path} is damaged (output {name!r} = {shown} is not a number)"
    npz = folder / "result.npz"
    try:
        import numpy as np
        with np.load(npz, allow_pickle=False) as data:
            data.files
    except Exception as exc:    # missing, truncated, not a zip
        return f"{npz} is damaged or missing ({one_line(exc)})"
    return None


def task_done(outdir, key: str) -> bool:
    """True when the task's result folder is complete (it is renamed into place at the end)
    and usable (:func:`result_problem`)."""
    return (run_dir(outdir, key) / "result.json").is_file() and \
        result_problem(outdir, key) is None


def collect_outputs(kind: str, columns: dict, info: dict) -> dict:
    """The scalar outputs of one run (the curves are read from its columns)."""
    import numpy as np
    if kind == "punch":
        depth = np.asarray(columns["depth"], dtype=float)
        res = np.asarray(columns["resistance"], dtype=float)
        if res.size == 0:
            return dict(peak_resistance=math.nan, peak_depth=math.nan,
                        plateau_resistance=math.nan)
        i = int(np.argmax(res))
        below = depth >= float(info["keel_depth"])
        plateau = float(np.mean(res[below])) if below.any() else math.nan
        return dict(peak_resistance=float(res[i]), peak_depth=float(depth[i]),
                    plateau_resistance=plateau)
    t = np.asarray(columns["time"], dtype=float)
    vx = np.asarray(columns["vx"], dtype=float)
    if vx.size == 0:
        return dict(min_speed=math.nan, time_of_min_speed=math.nan, mean_speed=math.nan)
    if t.size > 1 and t[-1] > t[0]:
        mean = float(np.trapezoid(vx, t) / (t[-1] - t[0]))
    else:
        mean = float(np.mean(vx))
    k = int(np.argmin(vx))          # the first row of the minimum (as run_ship's info)
    return dict(min_speed=float(vx[k]), time_of_min_speed=float(t[k]), mean_speed=mean)


#: The [sweep] accuracy knobs of the runs (`ridge punch/ship --frac/--sleep-speed/--contact-reuse`)
RUN_KNOB_NAMES = ("frac", "sleep_speed", "contact_reuse")


@dataclass(frozen=True)
class SweepRecord:
    """A sweep task's record: the folder DIR/runs/KEY (:func:`run_dir`), written whole under a
    temporary name and renamed into place; its events in DIR/logs (``log``). ``name``, ``sweep``,
    ``run`` (the sweep's run settings as planned) and ``params`` go into result.json."""

    name: str
    sweep: str
    run: dict
    params: dict
    log = True

    def done(self, outdir, task) -> bool:
        return task_done(outdir, task.key)

    def write(self, outdir, task, ran) -> dict:
        """Write the folder of ``ran`` (:class:`ridge_studies.tasks.TaskRun`); returns the report
        (key, status "ran" or, when another attempt's result is in place, "found")."""
        import numpy as np

        outdir, key, kind = Path(outdir), task.key, task.kind
        columns = {k: np.asarray(v, dtype=float) for k, v in ran.result.columns.items()}
        info = dict(ran.result.info)
        outputs = collect_outputs(kind, columns, info)
        wall = _time.perf_counter() - ran.started
        record = dict(key=key, name=self.name, sweep=self.sweep, kind=kind, run=self.run,
                      params=self.params, ridge=Path(ran.ridge_file).name,
                      ridge_creation=(ran.ridge.metadata.get("creation") or {}),
                      outputs=outputs, info=info, wall_time=wall, host=socket.gethostname(),
                      pid=os.getpid(), finished=_time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        runs = outdir / "runs"
        runs.mkdir(parents=True, exist_ok=True)
        tmp = runs / f".tmp-{key}-{socket.gethostname()}-{os.getpid()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        try:
            self._fill(tmp, task, ran.result, columns, record)
            if not self._rename(tmp, outdir, key):
                log_event(outdir, "run-found", key)
                return dict(key=key, status="found")
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)
        return dict(key=key, status="ran", wall_time=wall, outputs=outputs)

    def _fill(self, tmp: Path, task, result, columns: dict, record: dict) -> None:
        """result.npz, scene.toml, punch.csv or ship.csv and result.json into ``tmp``."""
        import numpy as np
        np.savez(tmp / "result.npz", **columns)
        knobs = {k: self.run[k] for k in RUN_KNOB_NAMES if self.run.get(k) is not None}
        comment = (f"sweep {self.sweep} task {task.key}\n"
                   + "\n".join(f"{p} = {v!r}" for p, v in self.params.items()))
        if knobs:
            comment += ("\nrun with " + " ".join(f"--{k.replace('_', '-')} {v:g}"
                                                 for k, v in knobs.items()))
        (tmp / "scene.toml").write_text(scene_toml(task.scene.data, comment), encoding="utf-8")
        if task.kind == "punch":
            from dem_core.punch import write_punch_csv
            write_punch_csv(tmp / "punch.csv", result.with_comment(comment))
        else:
            from ridge_cosim.ship_run import write_ship_csv
            write_ship_csv(tmp / "ship.csv", result.with_comment(comment))
        from dem_core.io.atomic import json_clean
        (tmp / "result.json").write_text(json.dumps(json_clean(record), indent=1,
                                                    default=str), encoding="utf-8")

    @staticmethod
    def _rename(tmp: Path, outdir: Path, key: str) -> bool:
        """Rename the finished folder into place (a damaged result there is replaced); False
        when another attempt's complete result got there first."""
        final = run_dir(outdir, key)
        runs = final.parent
        if final.exists() and not task_done(outdir, key):   # a damaged result: replaced
            stale = runs / f".tmp-damaged-{key}-{socket.gethostname()}-{os.getpid()}"
            try:
                os.rename(final, stale)
                shutil.rmtree(stale, ignore_errors=True)
            except OSError:
                pass
        try:
            os.rename(tmp, final)
        except OSError:
            if not task_done(outdir, key):    # not another attempt's complete result
                raise
            return False
        return True
