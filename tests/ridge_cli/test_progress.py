"""Progress helper: silent off a terminal or with --quiet; on a terminal it shows simulated time,
steps/s and the remaining time."""
from __future__ import annotations

import argparse
import io
import math

import pytest

from ridge_cli.progress import SimulationProgress, add_quiet_argument


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_silent_when_not_a_terminal():
    stream = io.StringIO()
    with SimulationProgress(10.0, stream=stream) as bar:
        for k in range(1, 101):
            bar.update(0.1 * k, 10 * k)
    assert not bar.enabled and stream.getvalue() == ""
    assert bar.sim_time == pytest.approx(10.0) and bar.steps == 1000


def test_log_lines_off_a_terminal_and_rates_after_a_continuation(monkeypatch):
    """A run in a log file gets a plain line every log_interval s of wall time; after
    continued_from the rate and ETA count from the continuation point."""
    import ridge_cli.progress as progress

    clock = [0.0]
    monkeypatch.setattr(progress._time, "perf_counter", lambda: clock[0])
    stream = io.StringIO()
    with SimulationProgress(100.0, stream=stream, desc="punch", log_interval=60.0) as bar:
        bar.continued_from(50.0, 5000)          # an earlier run did half
        for k in range(1, 6):
            clock[0] += 30.0                    # 30 s wall per update, 1 s simulated, 100 steps
            bar.update(50.0 + k, 5000 + 100 * k)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 3                      # at 60 s, 120 s, and the closing line
    assert lines[0].startswith("punch: 52/100 s simulated (52 %)")
    assert "3 steps/s" in lines[0]              # 200 steps in 60 s, not 5200
    assert bar.eta_seconds() == pytest.approx((100 - 55) * 30.0)   # 30 s wall per sim second
    # set-up and compilation before the first update do not count in the rate
    with SimulationProgress(10.0, stream=io.StringIO(), log_interval=1e9) as bar:
        clock[0] += 100.0
        bar.update(1.0, 100)
        clock[0] += 10.0
        bar.update(2.0, 200)
        assert bar.steps_per_second == pytest.approx(10.0)
        assert bar.eta_seconds() == pytest.approx(80.0)


def test_silent_with_quiet_on_a_terminal():
    stream = FakeTerminal()
    with SimulationProgress(10.0, quiet=True, stream=stream) as bar:
        bar.update(5.0, 50)
    assert not bar.enabled and stream.getvalue() == ""


def test_terminal_shows_time_rate_and_eta():
    stream = FakeTerminal()
    with SimulationProgress(4.0, stream=stream, desc="build", min_interval=0.0) as bar:
        bar.update(1.0, 250)
        assert math.isfinite(bar.eta_seconds()) and bar.eta_seconds() >= 0
        bar.update(2.0, 500)
    text = stream.getvalue()
    assert "build" in text and "steps/s" in text
    assert "2/4 s" in text  # simulated time / end time
    assert bar.steps_per_second > 0


def test_eta_unknown_before_progress_and_bad_end_time():
    with SimulationProgress(1.0, stream=io.StringIO()) as bar:
        assert bar.eta_seconds() == math.inf
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="end_time"):
            SimulationProgress(bad)


def test_quiet_flag():
    parser = argparse.ArgumentParser()
    add_quiet_argument(parser)
    assert parser.parse_args(["--quiet"]).quiet and not parser.parse_args([]).quiet


def test_expected_end_sets_the_bar_total_eta_and_log_line(monkeypatch):
    """A run that knows it ends before its cap (a ridge creation ends 2 s after the reversal)
    reports that estimate: ETA and percentage refer to it, the log line names the cap too."""
    import ridge_cli.progress as progress

    clock = [0.0]
    monkeypatch.setattr(progress._time, "perf_counter", lambda: clock[0])
    stream = io.StringIO()
    with SimulationProgress(120.0, stream=stream, desc="build", log_interval=60.0) as bar:
        bar.update(0.0, 0)
        clock[0] += 60.0
        bar.expect_end(30.0)
        bar.update(10.0, 1000)                   # 6 s wall per simulated second
        assert bar.eta_seconds() == pytest.approx(20.0 * 6.0)
        bar.expect_end(500.0)                    # never past the cap
        assert bar.expected_end == 120.0
        for bad in (math.nan, -1.0, None):
            bar.expect_end(bad)
            assert bar.expected_end is None
        assert bar.eta_seconds() == pytest.approx(110.0 * 6.0)
    line = stream.getvalue().splitlines()[0]
    assert line.startswith("build: 10/30 s simulated (expected end; at most 120 s) (33 %)")
    term = FakeTerminal()
    with SimulationProgress(120.0, stream=term, desc="build", min_interval=0.0) as bar:
        bar.expect_end(40.0)
        bar.update(20.0, 100)
    assert "20/40 s" in term.getvalue()
