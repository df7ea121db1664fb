"""Progress bar for simulations: simulated time / end time, steps per second, ETA.

Usage::

    with SimulationProgress(end_time=sim.max_time, quiet=args.quiet, desc="build") as bar:
        while running:
            ...
            bar.update(sim_time, steps)   # absolute simulated time (s) and total step count

The bar is drawn by tqdm on stderr when stderr is a terminal and ``quiet`` is false. When
stderr is a log file or a pipe (a run under nohup or a batch system) a plain line with the same
figures is written every ``log_interval`` s of wall time instead (default 60 s; a run shorter
than that writes nothing). Updates are throttled (``min_interval`` s) so calling it every step
costs little. Rates and the ETA count from the first update (not from the set-up and
compilation before it), and from the continuation point of a run continued from a checkpoint
(:meth:`SimulationProgress.continued_from`). A run whose end is decided on the way (the ridge
creation ends 2 s after its planes reverse, long before ``end_time``, its cap) can tell the bar
its current estimate (:meth:`SimulationProgress.expect_end`): the bar's 100 % and the ETA then
refer to that estimate, and the log line names it.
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
    log_interval : float >= 0, s
        Wall time between plain progress lines when the stream is not a terminal.
    """

    def __init__(self, end_time: float, *, quiet: bool = False, desc: str = "simulating",
                 stream=None, min_interval: float = 0.2, log_interval: float = 60.0):
        end_time = float(end_time)
        if not math.isfinite(end_time) or end_time <= 0:
            raise ValueError(f"end_time: must be a finite number > 0 (s), got {end_time}")
        if min_interval < 0:
            raise ValueError(f"min_interval: must be >= 0 (s), got {min_interval}")
        if not log_interval >= 0:
            raise ValueError(f"log_interval: must be >= 0 (s), got {log_interval}")
        self.end_time = end_time
        self.desc = desc
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = (not quiet) and bool(isatty and isatty())
        self.logging = (not quiet) and not self.enabled
        self.min_interval = float(min_interval)
        self.log_interval = float(log_interval)
        self.sim_time = 0.0
        self.steps = 0
        self.expected_end = None    # s: the run's own estimate of its end (expect_end)
        self._first = None      # (wall, sim_time, steps) at the first update
        self._updates = 0
        self._continued = False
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
        now = _time.perf_counter()
        self._updates += 1
        if self._first is None:
            # rates count from the first update: the set-up and compilation before it (a minute
            # on a large scene) would make the first ETA hours too long
            self._first = (now, self.sim_time, self.steps)
        if self._bar is not None:
            if now - self._last_draw < self.min_interval:
                return
            self._last_draw = now
            self._draw(now)
        elif self.logging:
            if self._last_draw == -math.inf:
                self._last_draw = self._start if self._start is not None else now
            if now - self._last_draw >= self.log_interval:
                self._last_draw = now
                self._log_line()

    def continued_from(self, sim_time: float, steps: int) -> None:
        """The run continues from a checkpoint at ``sim_time`` s after ``steps`` steps: rates
        and the ETA count from here, not from t = 0."""
        self.sim_time = float(sim_time)
        self.steps = int(steps)
        self._first = (_time.perf_counter(), self.sim_time, self.steps)
        self._continued = True

    def expect_end(self, sim_time) -> None:
        """The run now expects to end at ``sim_time`` s (<= end_time; None: back to end_time).
        Non-finite or non-positive values are ignored (None)."""
        if sim_time is not None:
            sim_time = float(sim_time)
            if not math.isfinite(sim_time) or sim_time <= 0:
                sim_time = None
            else:
                sim_time = min(sim_time, self.end_time)
        self.expected_end = sim_time
        if self._bar is not None:
            self._bar.total = self._end()

    def _end(self) -> float:
        return self.end_time if self.expected_end is None else max(self.expected_end,
                                                                   self.sim_time)

    def _draw(self, now: float) -> None:
        shown = min(max(self.sim_time, 0.0), self._end())
        self._bar.n = shown
        self._bar.set_postfix_str(f"{self.steps_per_second:,.0f} steps/s", refresh=False)
        self._bar.refresh()

    def _log_line(self) -> None:
        eta = self.eta_seconds()
        eta_text = "?" if not math.isfinite(eta) else (
            f"{eta / 60:.1f} min" if eta < 7200 else f"{eta / 3600:.1f} h")
        end = self._end()
        percent = 100.0 * min(max(self.sim_time, 0.0), end) / end
        bound = "" if self.expected_end is None else f" (expected end; at most {self.end_time:.4g} s)"
        print(f"{self.desc}: {self.sim_time:.4g}/{end:.4g} s simulated{bound} ({percent:.0f} %), "
              f"{self.steps} steps, {self.steps_per_second:,.0f} steps/s, ETA {eta_text}",
              file=self.stream, flush=True)

    def _since_first(self):
        if self._first is None:
            return 0.0, 0.0, 0
        wall0, sim0, steps0 = self._first
        if self._updates < 2 and not self._continued:
            if self._start is not None:     # one update only: count from the start
                wall0, sim0, steps0 = self._start, 0.0, 0
        return (max(_time.perf_counter() - wall0, 1e-12), self.sim_time - sim0,
                self.steps - steps0)

    @property
    def steps_per_second(self) -> float:
        """Steps per wall-clock second of this run (0 before the first update)."""
        elapsed, _, steps = self._since_first()
        return steps / elapsed if elapsed > 0 else 0.0

    def eta_seconds(self) -> float:
        """Estimated wall time left (s), from the simulated-time rate so far; inf if unknown."""
        elapsed, advanced, _ = self._since_first()
        if advanced <= 0:
            return math.inf
        return max(self._end() - self.sim_time, 0.0) * elapsed / advanced

    def __exit__(self, exc_type, exc, tb):
        if self.logging and self._first is not None and self._last_draw != -math.inf \
                and _time.perf_counter() - self._start >= self.log_interval:
            self._log_line()    # a closing line for runs long enough to have logged
        if self._bar is not None:
            self._draw(_time.perf_counter())
            self._bar.close()
            self._bar = None
        return False
