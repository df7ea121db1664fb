"""Run control against hostile input (issue 19): refuse runs that cannot finish or that would
allocate without bound, warn about a sliver that cuts the time step, and stop a run at Ctrl-C
only at a consistent state (so a checkpoint can be written there).

Limits (each names the figure, the limit and the override):

- pieces: at most :data:`MAX_PIECES` rubble pieces in one run;
- steps: at most :data:`MAX_STEPS` time steps (simulated time / dt) in one run;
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
           "check_pieces", "check_steps", "time_step_sliver", "SLIVER_RATIO",
           "deferred_interrupt", "interrupt_requested", "RunInterrupted"]

MAX_PIECES = 1_000_000
MAX_STEPS = 100_000_000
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


def check_steps(duration: float, dt: float, what: str, *, allow_large: bool = False) -> None:
    """Refuse a run of ``duration`` s simulated time at step ``dt`` s above the step limit."""
    if allow_large:
        return
    steps = float(duration) / float(dt) if dt > 0 else float("inf")
    if not steps <= MAX_STEPS:
        raise RunLimitError(f"{what}: {steps:.4g} time steps ({duration:.4g} s simulated at "
                            f"dt = {dt:.4g} s), limit {MAX_STEPS:,} steps; check "
                            f"ridge.young_modulus, ridge.frac and the piece sizes, or "
                            f"{_OVERRIDE}")


def time_step_sliver(sim):
    """(body, dt_body, dt_median) when one dynamic body's own stable step is more than
    :data:`SLIVER_RATIO` times below the median body's (a sliver setting the global dt), else
    None. Per body: dt_b = frac sqrt(m_b / k_b) against a rigid wall (the rule of
    :func:`dem_core.integrate.stable_time_step`)."""
    import numpy as np

    from .contact_law import characteristic_length, stiffness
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


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C, taken at a consistent state; ``checkpoint`` is the file saved there (or None)."""

    def __init__(self, time: float, checkpoint=None):
        self.time = float(time)
        self.checkpoint = checkpoint
        super().__init__(f"interrupted at t = {self.time:.6g} s")


_REQUESTED = threading.Event()


@contextlib.contextmanager
def deferred_interrupt():
    """While active (main thread only), Ctrl-C (SIGINT) only sets a flag that the run loops poll
    at a consistent state (:func:`interrupt_requested`); a second Ctrl-C interrupts at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if _REQUESTED.is_set():
            raise KeyboardInterrupt
        _REQUESTED.set()

    _REQUESTED.clear()
    old = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        _REQUESTED.clear()


def interrupt_requested() -> bool:
    """True after a Ctrl-C inside :func:`deferred_interrupt`."""
    return _REQUESTED.is_set()
