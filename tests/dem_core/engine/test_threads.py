"""Thread count chosen by timing (dem_core.engine.threads, issue 14 §4): the tuner keeps the fastest
count, re-probes, stays off when the user fixed the count, and never changes a result."""
import numba
import numpy as np
import pytest

import dem_core.engine.threads as threads_module
from dem_core.engine.simulation import Simulation, SimulationParameters
from dem_core.engine.threads import ThreadTuner, thread_tuner
from tests.support.bodies import two_block_scene


def test_tuner_runs_the_count_whose_steps_were_fastest(monkeypatch):
    cost = {1: 1.0, 2: 1.5, 4: 0.8}          # s per step at each count
    clock = [0.0]
    monkeypatch.setattr(threads_module.time, "perf_counter", lambda: clock[0])
    monkeypatch.setattr(threads_module.numba, "get_num_threads", lambda: 1)
    monkeypatch.setattr(threads_module.numba, "set_num_threads", lambda n: None)
    tuner = ThreadTuner(4, probe=3, period=10)
    assert tuner.candidates == [1, 2, 4]
    used = []
    for _ in range(3 * 4 + 10 + 3 * 4):
        tuner.before_step()
        used.append(tuner.current)
        clock[0] += cost[tuner.current]
        tuner.after_step()
    assert used[:12] == [1] * 4 + [2] * 4 + [4] * 4     # one uncounted step after each switch
    assert used[12:22] == [4] * 10                      # the fastest, for a period
    assert used[22:] == [1] * 4 + [2] * 4 + [4] * 4     # then probe again
    assert tuner.history[0][1] == pytest.approx({1: 1.0, 2: 1.5, 4: 0.8})


def test_a_count_far_slower_than_the_best_is_dropped_after_two_steps(monkeypatch):
    cost = {1: 1.0, 2: 500.0}                # a spinning step on a loaded machine
    clock = [0.0]
    monkeypatch.setattr(threads_module.time, "perf_counter", lambda: clock[0])
    monkeypatch.setattr(threads_module.numba, "get_num_threads", lambda: 1)
    monkeypatch.setattr(threads_module.numba, "set_num_threads", lambda n: None)
    tuner = ThreadTuner(2, probe=8, period=5)
    used = []
    for _ in range(9 + 2 + 5 + 9 + 2 + 10 + 1):
        tuner.before_step()
        used.append(tuner.current)
        clock[0] += cost[tuner.current]
        tuner.after_step()
    # 2 threads dropped after one counted step; the choice confirmed, the period doubles
    assert used == [1] * 9 + [2] * 2 + [1] * 5 + [1] * 9 + [2] * 2 + [1] * 10 + [1]


def test_tuner_is_off_when_the_user_fixed_the_count(monkeypatch):
    monkeypatch.setenv("NUMBA_NUM_THREADS", "2")
    assert thread_tuner() is None
    monkeypatch.delenv("NUMBA_NUM_THREADS")
    if numba.config.NUMBA_NUM_THREADS > 1:
        assert thread_tuner() is not None
        saved = numba.get_num_threads()
        try:
            numba.set_num_threads(1)     # lowered by the caller: respected
            sim = Simulation(two_block_scene(), SimulationParameters(),
                             effects=("gravity", "damping", "friction"))
            assert sim._thread_tuner is None
        finally:
            numba.set_num_threads(saved)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two threads")
def test_switching_threads_every_step_changes_no_result():
    one = Simulation(two_block_scene(), SimulationParameters(threads=1, n_chunks=6),
                     effects=("gravity", "damping", "friction"))
    tuned = Simulation(two_block_scene(), SimulationParameters(n_chunks=6),
                       effects=("gravity", "damping", "friction"))
    tuned._thread_tuner = ThreadTuner(2, probe=1, period=1)  # 1, 1, 2, 2, (chosen), 1, ...
    saved = numba.get_num_threads()
    one.step(150)
    tuned.step(150)
    assert numba.get_num_threads() == saved           # step() leaves the count as it found it
    for a, b in ((one.world.position, tuned.world.position), (one.force, tuned.force),
                 (one.world.quaternion, tuned.world.quaternion)):
        assert np.array_equal(a, b)
