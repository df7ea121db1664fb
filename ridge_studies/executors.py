"""Executors of :class:`ridge_studies.tasks.RunTask` lists, one interface for the accuracy study and
the sweeps: :class:`SerialExecutor` (this process, one task after the other),
:class:`ProcessPoolExecutor` (fresh spawned worker processes, one numba thread each) and
:class:`DaskExecutor` (a local Dask cluster or a running scheduler).

``executor.run(tasks, outdir, on_result, on_event)`` builds each ridge the tasks need
(:class:`ridge_studies.tasks.RidgeBuild` whose file is not in DIR yet) once, runs every task after
its ridge (:func:`ridge_studies.tasks.execute`: the task writes its own record atomically, so a stopped
study or sweep resumes), and calls ``on_result(task, report, error)`` in this process as each
task finishes (those finishing together in submission order; ``error`` the exception of a task
or of its ridge's build, else None; an exception ``on_result`` raises stops the run). The
serial and process-pool executors hand the workers' :func:`ridge_studies.tasks.note` messages
(("building", key), ("built", key, build_s)) to ``on_event(*message)`` while the tasks run.
An executor is a context manager: the Dask one connects (or starts its cluster) on entry and
closes what it started on exit. Ctrl-C stops the caller's loop; a process pool then lets its
workers wind down (the ``with`` block of concurrent.futures), Dask closes the client and the
cluster it started.
"""
from __future__ import annotations

import itertools
import multiprocessing
import os
import queue
from concurrent.futures import FIRST_COMPLETED, wait
from concurrent.futures import ProcessPoolExecutor as _Pool
from pathlib import Path

from ridge_studies.tasks import RidgeBuild, build_ridge_file, execute, set_sink

__all__ = ["DaskExecutor", "Executor", "ProcessPoolExecutor", "SchedulerError",
           "SerialExecutor", "ridges_to_build"]


class SchedulerError(ValueError):
    """The Dask scheduler given cannot be reached."""


def ridges_to_build(tasks, outdir) -> dict:
    """{ridge key: RidgeBuild} of the ridges ``tasks`` need that are not in ``outdir`` yet, in
    the order the tasks first need them."""
    builds = {}
    for t in tasks:
        r = t.ridge
        if isinstance(r, RidgeBuild) and r.key not in builds and not r.path(outdir).is_file():
            builds[r.key] = r
    return builds


class Executor:
    """The interface (module docstring); also a context manager that holds nothing."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def run(self, tasks, outdir, on_result, on_event=None) -> None:  # pragma: no cover
        raise NotImplementedError


class SerialExecutor(Executor):
    """The tasks one after the other in this process; a ridge is built when the first task
    needs it (a failed build fails that task; the next task of the ridge tries again)."""

    def run(self, tasks, outdir, on_result, on_event=None) -> None:
        builds = ridges_to_build(tasks, outdir)
        ready = {}
        previous = set_sink(None if on_event is None else (lambda m: on_event(*m)))
        try:
            for t in tasks:
                try:
                    key = t.ridge_key
                    if key in builds and key not in ready:
                        ready[key] = build_ridge_file(builds[key], str(outdir))
                    report, error = execute(t, str(outdir), ready.get(key)), None
                except Exception as exc:   # noqa: BLE001 - the task's failure, reported
                    report, error = None, exc
                on_result(t, report, error)
        finally:
            set_sink(previous)


#: Fresh worker processes (a forked child of a process whose OpenMP threads ran can hang).
_SPAWN = multiprocessing.get_context("spawn")


def _worker_init(events=None):
    os.environ["NUMBA_NUM_THREADS"] = "1"
    # a multiprocessing queue is passed at a worker's start, not per task
    set_sink(None if events is None else events.put)


def _relay(events, on_event) -> None:
    """Hand the workers' messages waiting on ``events`` to ``on_event``."""
    if events is None or on_event is None:
        return
    while True:
        try:
            message = events.get_nowait()
        except queue.Empty:
            return
        on_event(*message)


class ProcessPoolExecutor(Executor):
    """A pool of ``workers`` spawned processes (default: the machine's cores; never more than
    the tasks), NUMBA_NUM_THREADS = 1 each; the workers' messages reach ``on_event`` through a
    queue, relayed every 0.5 s and after each finished task."""

    def __init__(self, workers: int | None = None):
        self.workers = workers

    def run(self, tasks, outdir, on_result, on_event=None) -> None:
        if not tasks:
            return
        builds = ridges_to_build(tasks, outdir)
        n = max(1, min(self.workers or os.cpu_count() or 1, len(tasks)))
        events = _SPAWN.Queue() if on_event is not None and builds else None
        out = str(outdir)
        with _Pool(max_workers=n, initializer=_worker_init, initargs=(events,),
                   mp_context=_SPAWN) as pool:
            order = itertools.count()
            futures = {}    # future -> (submission number, "build" or "run", key or task)
            waiting = {}    # ridge key -> the tasks that wait for its build
            for t in tasks:
                key = t.ridge_key
                if key not in builds:
                    futures[pool.submit(execute, t, out)] = (next(order), "run", t)
                    continue
                if key not in waiting:
                    waiting[key] = []
                    futures[pool.submit(build_ridge_file, builds[key], out)] = (
                        next(order), "build", key)
                waiting[key].append(t)
            while futures:
                finished, _ = wait(futures, timeout=0.5, return_when=FIRST_COMPLETED)
                _relay(events, on_event)
                for f in sorted(finished, key=lambda f: futures[f][0]):
                    _, what, item = futures.pop(f)
                    if what == "run":
                        _report(f, item, on_result)
                        continue
                    try:
                        ready = f.result()
                    except Exception as exc:   # noqa: BLE001 - its tasks' failure
                        for t in waiting.pop(item):
                            on_result(t, None, exc)
                        continue
                    for t in waiting.pop(item):
                        futures[pool.submit(execute, t, out, ready)] = (next(order), "run", t)
            _relay(events, on_event)


def _report(future, task, on_result) -> None:
    try:
        report, error = future.result(), None
    except Exception as exc:   # noqa: BLE001 - one task's failure, reported
        report, error = None, exc
    on_result(task, report, error)


def _machine_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def _scheduler_has_bokeh() -> bool:
    import importlib.util
    return importlib.util.find_spec("bokeh") is not None


def _dashboard_text(client) -> str:
    try:
        services = client.scheduler_info().get("services", {})
    except Exception:  # pragma: no cover - scheduler gone
        services = {}
    if "dashboard" not in services:
        return (f"Dask dashboard: none (the scheduler at {client.scheduler.address} serves no "
                f"dashboard)")
    link = client.dashboard_link
    try:
        bokeh = bool(client.run_on_scheduler(_scheduler_has_bokeh))
    except Exception:  # pragma: no cover - scheduler refuses to run functions
        bokeh = True
    if bokeh:
        return f"Dask dashboard: {link}"
    base = link.rsplit("/", 1)[0]
    return (f"Dask dashboard: {link} - the scheduler lacks bokeh >= 3.1 (pip install bokeh), so "
            f"that page only says so; the worker list is at {base}/info/main/workers.html")


def _one_line(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".strip()
    return " ".join(text.split())[:500]


class DaskExecutor(Executor):
    """Tasks on Dask: ``scheduler`` the address of a running scheduler (``tcp://host:8786``;
    left running), else a LocalCluster of ``workers`` processes (default: the cores), one Dask
    thread and ``numba_threads`` numba threads each, its dashboard at ``dashboard_address``.
    ``say(line)`` gets the cluster and dashboard lines. Each ridge is a task of its own that its
    runs depend on; runs go before the next ridge build (priority), so a finished ridge's runs
    start first. A killed worker loses only its running task (Dask runs it again)."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None,
                 numba_threads: int = 1, dashboard_address: str | None = ":8787", say=None):
        self.scheduler, self.workers, self.numba_threads = scheduler, workers, numba_threads
        self.dashboard_address = dashboard_address
        self.say = say or (lambda line: None)
        self.client = self.cluster = None

    def __enter__(self):
        from distributed import Client, LocalCluster
        say = self.say
        if self.scheduler is not None:
            try:
                self.client = Client(self.scheduler, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise SchedulerError(f"--scheduler: cannot connect to {self.scheduler!r}: "
                                     f"{_one_line(exc)}") from None
            n = len(self.client.scheduler_info().get("workers", {}))
            say(f"Dask scheduler {self.scheduler}: {n} workers now")
        else:
            n = _machine_cores() if self.workers is None else int(self.workers)
            env = {"NUMBA_NUM_THREADS": str(int(self.numba_threads))}
            import warnings
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address=self.dashboard_address, env=env)
            for w in caught:    # a busy dashboard port moves elsewhere: the dashboard line
                if "already in use" not in str(w.message):     # says where
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            self.client = Client(self.cluster)
            say(f"local Dask cluster: {n} worker processes, 1 task and {self.numba_threads} "
                f"numba thread(s) each")
        say(_dashboard_text(self.client))
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        self.client = self.cluster = None
        return False

    def run(self, tasks, outdir, on_result, on_event=None) -> None:
        from distributed import as_completed
        client = self.client
        out = str(Path(outdir).resolve())
        built = {key: client.submit(build_ridge_file, spec, out, key=f"ridge-{key}", pure=False)
                 for key, spec in ridges_to_build(tasks, outdir).items()}
        futures = {}
        for t in tasks:
            ridge = built.get(t.ridge_key)
            args = (t, out) if ridge is None else (t, out, ridge)
            # runs first: a finished ridge's runs go before the next ridge is built
            futures[client.submit(execute, *args, key=f"run-{t.key}", pure=False,
                                  priority=1)] = t
        del built
        for future in as_completed(list(futures)):
            t = futures.pop(future)
            try:
                report, error = future.result(), None
            except Exception as exc:   # noqa: BLE001 - one task's failure, reported
                report, error = None, exc
            future.release()
            on_result(t, report, error)
