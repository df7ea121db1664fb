"""Progress bar for simulations: simulated time / end time, steps per second, ETA.

Usage::

    with SimulationProgress(end_time=sim.max_time, quiet=args.quiet, desc="build") as bar:
        while running:
            ...
            bar.update(sim_time, steps)   # absolute simulated time (s) and total step count

The bar is drawn by tqdm on stderr, only when stderr is a terminal and ``quiet`` is false;
otherwise every call is a cheap no-op (no output in logs, pipes or tests). Updates are
throttled (``min_interval`` s) so calling it every step costs little.
"""
from __future__ import annotations

import math
import sys
import time as _time

__all__ = ["SimulationProgress", "add_quiet_argument"]


def add_quiet_argument(parser) -> None:
    """Add the common ``-q/--quiet`` flag (no progress bar) to an argparse parser."""
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


class SimulationProgress:
    """Context manager over tqdm showing simulated time against ``end_time`` (s).

    Parameters
    ----------
    end_time : float > 0, s
        Simulated time at which the run ends (the bar's 100 %).
    quiet : bool
        True disables the bar.
    desc : str
        Label in front of the bar.
    stream : file, default sys.stderr
        Where to draw; the bar is enabled only if ``stream.isatty()``.
    min_interval : float >= 0, s
        Minimum wall time between redraws.
    """

    def __init__(self, end_time: float, *, quiet: bool = False, desc: str = "simulating",
                 stream=None, min_interval: float = 0.2):
        end_time = float(end_time)
        if not math.isfinite(end_time) or end_time <= 0:
            raise ValueError(f"end_time: must be a finite number > 0 (s), got {end_time}")
        if min_interval < 0:
            raise ValueError(f"min_interval: must be >= 0 (s), got {min_interval}")
        self.end_time = end_time
        self.desc = desc
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = (not quiet) and bool(isatty and isatty())
        self.min_interval = float(min_interval)
        self.sim_time = 0.0
        self.steps = 0
        self._bar = None
        self._start = None
        self._last_draw = -math.inf

    # tqdm's own rate and ETA assume units of the bar (here: simulated seconds); steps/s is
    # shown in the postfix, computed from the step count over wall time.
    def __enter__(self) -> "SimulationProgress":
        self._start = _time.perf_counter()
        if self.enabled:
            from tqdm import tqdm
            self._bar = tqdm(total=self.end_time, desc=self.desc, file=self.stream, unit="s sim",
                             bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.3g}/{total:.3g} s "
                                        "[{elapsed}<{remaining}{postfix}]",
                             dynamic_ncols=True, leave=True)
        return self

    def update(self, sim_time: float, steps: int) -> None:
        """Report the current simulated time (s, absolute) and total number of steps taken."""
        self.sim_time = float(sim_time)
        self.steps = int(steps)
        if self._bar is None:
            return
        now = _time.perf_counter()
        if now - self._last_draw < self.min_interval:
            return
        self._last_draw = now
        self._draw(now)

    def _draw(self, now: float) -> None:
        elapsed = max(now - self._start, 1e-12)
        shown = min(max(self.sim_time, 0.0), self.end_time)
        self._bar.n = shown
        self._bar.set_postfix_str(f"{self.steps / elapsed:,.0f} steps/s", refresh=False)
        self._bar.refresh()

    @property
    def steps_per_second(self) -> float:
        """Steps per wall-clock second since entering (0 before the first update)."""
        if self._start is None:
            return 0.0
        return self.steps / max(_time.perf_counter() - self._start, 1e-12)

    def eta_seconds(self) -> float:
        """Estimated wall time left (s), from the simulated-time rate so far; inf if unknown."""
        if self._start is None or self.sim_time <= 0:
            return math.inf
        elapsed = _time.perf_counter() - self._start
        return max(self.end_time - self.sim_time, 0.0) * elapsed / self.sim_time

    def __exit__(self, exc_type, exc, tb):
        if self._bar is not None:
            self._draw(_time.perf_counter())
            self._bar.close()
            self._bar = None
        return False
