"""Run control against hostile input (issue 19): refuse runs that cannot finish or that would
allocate without bound, warn about a sliver that cuts the time step, and stop a run at Ctrl-C
or SIGTERM only at a consistent state (so a checkpoint can be written there).

Limits (each names the figure, the limit and the override):

- pieces: at most :data:`MAX_PIECES` rubble pieces in one run;
- steps: at most :data:`MAX_STEPS` time steps (simulated time / dt) in one run, DEM steps and
  a co-simulation's communication steps alike, and in one ``Simulation.step(n)`` call;
- memory: the estimate :data:`BYTES_PER_PIECE` x pieces at most :data:`MEMORY_FRACTION` of the
  machine's physical memory.

``allow_large=True`` (CLI ``--allow-large``) lifts all three for users who mean it.
"""
from __future__ import annotations

import contextlib
import os
import signal
import threading

__all__ = ["RunLimitError", "MAX_PIECES", "MAX_STEPS", "BYTES_PER_PIECE", "MEMORY_FRACTION",
           "check_pieces", "check_steps", "check_step_count", "check_time_step",
           "MIN_DT", "MAX_TASKS", "MAX_WORKERS_PER_CORE", "check_tasks", "check_workers",
           "machine_cores", "time_step_sliver",
           "SLIVER_RATIO",
           "deferred_interrupt", "interrupt_requested", "RunInterrupted", "SignalInterrupt",
           "STOP_SIGNALS", "stop_signals_raise"]

MAX_PIECES = 1_000_000
MAX_STEPS = 100_000_000
#: the smallest stability limit sqrt(m/k) (the DEM step at frac = 1) a run may have, s; the
#: scenes' physical ranges give more than 1e-9 s
MIN_DT = 1e-12
#: a sweep's tasks without --allow-large (a plan of more is refused before any task's scene is
#: resolved: each is parsed and checked, and each is a run)
MAX_TASKS = 10_000
#: worker processes, and numba threads per worker, per core of this machine (a sweep's
#: local cluster): more only oversubscribe the cores
MAX_WORKERS_PER_CORE = 4
# engine state, contact list (~10 pairs a piece), clipping scratch and output rows per piece:
# an estimate from the footprint of the full-scale scenes (punch_180: 3105 pieces), rounded up
BYTES_PER_PIECE = 16_000
MEMORY_FRACTION = 0.5
SLIVER_RATIO = 100.0


class RunLimitError(ValueError):
    """A run refused before it starts: too many pieces, steps or bytes for this machine."""


def _physical_memory() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):   # pragma: no cover - not POSIX
        return float("inf")


_OVERRIDE = "pass --allow-large (Python: allow_large=True) if you mean it"


def check_pieces(n_pieces, what: str, *, allow_large: bool = False) -> None:
    """Refuse ``n_pieces`` (a float is fine: an estimate that may be huge) above the piece limit
    or the memory estimate; ``what`` says where the count comes from."""
    if allow_large:
        return
    n = float(n_pieces)
    if not n <= MAX_PIECES:
        raise RunLimitError(f"{what}: {n:.4g} rubble pieces, limit {MAX_PIECES:,} pieces; "
                            f"{_OVERRIDE}")
    need = n * BYTES_PER_PIECE
    have = MEMORY_FRACTION * _physical_memory()
    if need > have:
        raise RunLimitError(f"{what}: {n:.4g} pieces need about {need / 2**30:.3g} GiB, limit "
                            f"{have / 2**30:.3g} GiB ({MEMORY_FRACTION:g} of this machine's "
                            f"memory); {_OVERRIDE}")


_DEM_HINT = "check ridge.young_modulus, ridge.frac and the piece sizes"


def check_steps(duration: float, dt: float, what: str, *, allow_large: bool = False,
                kind: str = "time steps", hint: str = _DEM_HINT) -> None:
    """Refuse a run of ``duration`` s simulated time at step ``dt`` s above the step limit
    (DEM steps, or with ``kind``/``hint`` communication steps: the same limit, the same
    override)."""
    if allow_large:
        return
    try:
        steps = float(duration) / float(dt) if dt > 0 else float("inf")
    except (OverflowError, ZeroDivisionError):
        steps = float("inf")
    if not steps <= MAX_STEPS:
        raise RunLimitError(f"{what}: {steps:.4g} {kind} ({duration:.4g} s simulated at "
                            f"dt = {dt:.4g} s), limit {MAX_STEPS:,} steps; {hint}, or "
                            f"{_OVERRIDE}")


def check_time_step(dt: float, young_dynamic: float, young_max: float, mass_min: float, *,
                    allow_large: bool = False) -> None:
    """Refuse a stability limit ``dt`` = sqrt(m/k) of the stiffest contact (the DEM step at
    frac = 1) below :data:`MIN_DT` (``Simulation``; a Young's modulus of 1e300 Pa gives
    1e-150 s: no run can advance), naming the stiffest modulus and the lightest body."""
    if allow_large:
        return
    if not dt >= MIN_DT:
        raise RunLimitError(f"the stability limit sqrt(m/k) of the stiffest contact, {dt:.4g} s, "
                            f"is below the floor {MIN_DT:g} s of a DEM time step (no run can "
                            f"advance): the stiffest Young's modulus is {young_max:.4g} Pa "
                            f"(dynamic bodies {young_dynamic:.4g} Pa), the lightest body "
                            f"{mass_min:.4g} kg; check the moduli and the masses, or "
                            f"{_OVERRIDE}")


def machine_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def check_tasks(count: int, what: str, *, allow_large: bool = False,
                override: str = _OVERRIDE) -> None:
    """Refuse a plan of more than :data:`MAX_TASKS` tasks."""
    if allow_large:
        return
    if count > MAX_TASKS:
        raise RunLimitError(f"{what}: {count:,} tasks, limit {MAX_TASKS:,} tasks without "
                            f"confirmation (each task is a run); vary fewer values, or "
                            f"{override}")


def check_workers(workers, threads, *, names=("--workers", "--numba-threads"),
                  allow_large: bool = False, override: str = _OVERRIDE) -> None:
    """Refuse ``workers`` processes (None: one per core) with ``threads`` numba threads each
    beyond :data:`MAX_WORKERS_PER_CORE` x this machine's cores (each figure, and their
    product); ``names`` are what the user typed for the two."""
    if allow_large:
        return
    cores = machine_cores()
    limit = MAX_WORKERS_PER_CORE * cores
    n = cores if workers is None else int(workers)
    t = int(threads)
    where = f"{MAX_WORKERS_PER_CORE} x the {cores} cores of this machine"
    if n > limit:
        raise RunLimitError(f"{names[0]}: {n} worker processes, limit {limit} ({where}); "
                            f"give {names[0]} <= {limit}, or {override}")
    if t > limit:
        raise RunLimitError(f"{names[1]}: {t} threads per worker, limit {limit} ({where}); "
                            f"give {names[1]} <= {limit}, or {override}")
    if n * t > limit:
        raise RunLimitError(f"{names[0]} x {names[1]}: {n} workers x {t} threads = {n * t} "
                            f"threads, limit {limit} ({where}); lower either, or {override}")


def check_step_count(n, what: str, *, allow_large: bool = False) -> None:
    """Refuse ``n`` time steps asked for at once (``Simulation.step(n)``) above the limit."""
    if allow_large:
        return
    if not n <= MAX_STEPS:
        raise RunLimitError(f"{what}: {float(n):.4g} time steps asked for at once, limit "
                            f"{MAX_STEPS:,} steps; step in smaller chunks, or pass "
                            f"allow_large=True if you mean it")


def time_step_sliver(sim):
    """(body, dt_body, dt_median) when one dynamic body's own stable step is more than
    :data:`SLIVER_RATIO` times below the median body's (a sliver setting the global dt), else
    None. Per body: dt_b = frac sqrt(m_b / k_b) against a rigid wall (the rule of
    :func:`dem_core.engine.integrate.stable_time_step`)."""
    import numpy as np

    from dem_core.engine.contact_law import characteristic_length, stiffness
    w = sim.world
    p = sim.params
    d = sim._dynamic
    if d.size < 2:
        return None
    m = 1.0 / w.inverse_mass[d]
    young = w.young[d]
    lc = characteristic_length(w.lc_radius[d], np.inf, p.lc_factor, p.lc_fixed)
    k = stiffness(young, w.max_face_area[d], lc, p.tangential_stiffness_ratio)
    dt_body = p.frac * np.sqrt(m / k)
    i = int(np.argmin(dt_body))
    median = float(np.median(dt_body))
    if dt_body[i] * SLIVER_RATIO < median:
        return int(d[i]), float(dt_body[i]), median
    return None


#: the signals a run takes as a request to stop: Ctrl-C and what schedulers, ``timeout`` and
#: ``docker stop`` send
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class SignalInterrupt(KeyboardInterrupt):
    """A stop signal (SIGINT or SIGTERM) taken at once: outside a run loop, or the second one.
    A KeyboardInterrupt, so every ``with`` (temporary folders, FMU instances) unwinds."""

    def __init__(self, signum: int = signal.SIGINT):
        self.signum = int(signum)
        super().__init__(signal.Signals(self.signum).name)


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM, taken at a consistent state; ``checkpoint`` is the file saved there
    (or None); ``signum`` the signal (by default the one :func:`deferred_interrupt` took)."""

    def __init__(self, time: float, checkpoint=None, signum: int | None = None):
        self.time = float(time)
        self.checkpoint = checkpoint
        self.signum = int(signum if signum is not None else (_SIGNUM[0] or signal.SIGINT))
        super().__init__(f"interrupted at t = {self.time:.6g} s")


_REQUESTED = threading.Event()
_SIGNUM = [0]


def _raise_at_once(signum, frame):
    raise SignalInterrupt(signum)


@contextlib.contextmanager
def stop_signals_raise():
    """While active (main thread only), SIGTERM, like Ctrl-C, raises a KeyboardInterrupt
    (:class:`SignalInterrupt`) instead of killing the process: the ``with`` blocks unwind
    (temporary folders removed, FMUs freed) and the CLI says one line and exits 128 + signal."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _raise_at_once) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


@contextlib.contextmanager
def deferred_interrupt():
    """While active (main thread only), Ctrl-C (SIGINT) or SIGTERM only sets a flag that the
    run loops poll at a consistent state (:func:`interrupt_requested`); a second one
    interrupts at once (:class:`SignalInterrupt`)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if _REQUESTED.is_set():
            raise SignalInterrupt(signum)
        _SIGNUM[0] = signum
        _REQUESTED.set()

    _REQUESTED.clear()
    _SIGNUM[0] = 0
    old = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, previous in old.items():
            signal.signal(s, previous)
        _REQUESTED.clear()
        _SIGNUM[0] = 0


def interrupt_requested() -> bool:
    """True after a Ctrl-C or SIGTERM inside :func:`deferred_interrupt`."""
    return _REQUESTED.is_set()
