"""Thread count chosen by measurement, for cores shared with other work (issue 14 §4).

A DEM step is a handful of short parallel regions; numba's OpenMP threads spin between them.
On free cores all threads are fastest, but beside another busy process the spinning threads
stall each other: on 2 cores with one other busy process the dense pack ran at 75 000
particle-steps/s on 2 threads against ~190 000 on 1. The load changes during a long run (a
sweep's other tasks start and end), so the count is not chosen once: :class:`ThreadTuner` times
a few steps at each candidate count every ``period`` steps and runs the fastest until the next
probe. The kernels' results do not depend on the thread count (each body's or pair's result is
written by one iteration, static chunks), so tuning changes the wall time only, never a result.

The tuner is used when the user has not fixed the count: it stays off when NUMBA_NUM_THREADS is
set in the environment, or when only one thread is available.
"""
from __future__ import annotations

import os
import time

import numba

__all__ = ["ThreadTuner", "thread_tuner"]


class ThreadTuner:
    """Chooses the numba thread count of the calling thread by timing steps.

    Call :meth:`before_step` before and :meth:`after_step` after each step. Probe: ``probe``
    steps at each candidate count (1, 2, 4, ... and the maximum, fewest first), the median step
    time of each (the first step after a switch is not counted); a count whose first counted
    step is over four times the best median so far is dropped at once (on a loaded machine a
    spinning step can cost 1000 x a single-thread one); then ``period`` steps at the fastest.
    The period doubles each time a probe confirms the last choice (up to ``max_period``) and
    falls back to ``period`` when the choice changes, so a steady load is probed rarely.
    """

    def __init__(self, max_threads: int, probe: int = 12, period: int = 3000,
                 max_period: int = 96000):
        counts = {1, int(max_threads)}
        k = 2
        while k < max_threads:
            counts.add(k)
            k *= 2
        self.candidates = sorted(counts)
        self.probe = int(probe)
        self.period = int(period)
        self.max_period = int(max_period)
        self._period = int(period)
        self.chosen = int(max_threads)
        self.history: list[tuple[int, dict]] = []   # (step, {threads: median s}) per probe
        self._times: dict[int, list[float]] = {}
        self._index = 0           # candidate being probed; len(candidates) = running
        self._left = self.probe + 1
        self._run_left = 0
        self._steps = 0
        self._t0 = 0.0

    @property
    def current(self) -> int:
        if self._index < len(self.candidates):
            return self.candidates[self._index]
        return self.chosen

    def before_step(self) -> None:
        threads = self.current
        if numba.get_num_threads() != threads:
            numba.set_num_threads(threads)
        self._t0 = time.perf_counter()

    def after_step(self) -> None:
        wall = time.perf_counter() - self._t0
        self._steps += 1
        if self._index >= len(self.candidates):
            self._run_left -= 1
            if self._run_left <= 0:       # probe again: the load may have changed
                self._index, self._left, self._times = 0, self.probe + 1, {}
            return
        threads = self.candidates[self._index]
        if self._left <= self.probe:      # the first step after a switch is not counted
            self._times.setdefault(threads, []).append(wall)
        self._left -= 1
        best = min((sorted(t)[len(t) // 2] for n, t in self._times.items() if n != threads),
                   default=None)
        mine = self._times.get(threads, [])
        if best is not None and mine and min(mine) > 4.0 * best:
            self._left = 0                # clearly slower: no need to finish its probe
        if self._left == 0:
            self._index += 1
            self._left = self.probe + 1
            if self._index == len(self.candidates):
                medians = {n: sorted(t)[len(t) // 2] for n, t in self._times.items()}
                choice = min(medians, key=medians.get)
                self._period = (min(2 * self._period, self.max_period)
                                if self.history and choice == self.chosen else self.period)
                self.chosen = choice
                self.history.append((self._steps, medians))
                self._run_left = self._period


_SHARED: list[ThreadTuner] = []


def thread_tuner() -> ThreadTuner | None:
    """The process's tuner when the thread count is free to choose (NUMBA_NUM_THREADS not set,
    more than one thread available), else None. One tuner for every Simulation of the process,
    so a new engine starts at the count measured best and does not probe from scratch."""
    if os.environ.get("NUMBA_NUM_THREADS"):
        return None
    available = numba.config.NUMBA_NUM_THREADS
    if available < 2:
        return None
    if not _SHARED:
        _SHARED.append(ThreadTuner(available))
    return _SHARED[0]
