"""A co-simulation master over FMI 2.0 co-simulation FMUs (fmpy). It knows nothing of ships or ice:
named FMU instances, connections between their variables, constant inputs, a step rule.

* ``Network``: ``add(name, fmu_path, parameters)``, ``connect("a.out", "b.in")`` (a variable
  name may hold dots: ``"ship.state.vx"`` is instance ``ship``, variable ``state.vx``),
  ``set_input("propeller.n", 10.0)``, ``record([...])``.
* Coupling (:func:`Network.run`):

  - ``"gauss-seidel"``: instances step one after the other in the order they were added; before
    each ``doStep`` its inputs are set from the sources' current outputs, so an instance added
    after its source sees the source's outputs at the step END (FMI feedthrough outputs are
    read after the new inputs are set).
  - ``"jacobi"``: every instance's inputs are set from the outputs at the step START, then all
    step (the order does not matter; libcosim's fixed-step algorithm does the same).
  - ``extrapolation=True`` (Jacobi): each connected input gets the source's value linearly
    extrapolated to the step end from the last two communication points (from the second
    step on), instead of the value at the step start.

* Step rule: a fixed communication step ``step``, or with ``tolerance`` an error-controlled step
  (below): a step's local error is estimated on the ``monitor`` signals; a step whose error
  exceeds the tolerance is rejected and redone from the FMU states saved before it
  (``fmi2GetFMUstate``/``fmi2SetFMUstate``, every FMU must support them) with a smaller step;
  quiet stretches grow it again (at most x2 per step, at most ``max_step``).

  Error estimate (a predictor–corrector estimate of the coupling error): after a step, every
  instance that owns a monitored signal is stepped once more from its saved state with the
  inputs now at the step END (the other instances' new outputs), and the monitored signals of
  that corrector step are compared with those of the step taken (the predictor, which used the
  step-start or extrapolated inputs). The difference is the part of the step that the coupling
  got wrong; the step keeps the predictor (the state the other instances saw). The error per
  unit time relative to the signal's scale, e = |y_corr - y_pred| / (h · scale), must stay
  below ``tolerance``; as e grows like h for a first-order coupling, the next step is
  h_new = h · clip(0.8 tol / e, 0.5, 2). ``tolerance`` is thus a drift rate: the global error
  of a run of length T stays near ``tolerance · scale · T`` or below. Re-stepping costs one
  extra ``doStep`` of the monitored instances only (the state owner, not the DEM).

Instability: ``watch`` signals ({signal: scale}, smooth states such as a body's pose and
velocity) are checked after every accepted fixed step. Their increments are taken in windows of
W = ``UNSTABLE_WINDOW`` steps. A signal is unstable when (a) each of the last three windows holds
a change of sign of the increment (an oscillation of a few steps a period: barely resolved by
the step), the largest increment grows by at least ``UNSTABLE_GROWTH`` from window to window,
and the last exceeds 1 % of the signal's scale (no round-off chatter); or (b) the increments of
the last window change sign twice and swing by more than the scale itself per step (an
instability that saturated, e.g. a hull thrown out of the water). The run then stops with a
:class:`CosimError` naming the signal, the time and the swing — a communication step beyond the
coupling's stability limit — instead of running on into overflow. A physical oscillation
resolved by the step (tens of steps a period) changes the sign of its increments once in half a
period and never trips it. The error-controlled step does not stop: it rejects such steps and
shrinks.

Results: :meth:`Network.run` returns a dict of numpy arrays, ``"time"`` plus every recorded
signal, one row per accepted communication point, and :attr:`Network.statistics` (steps,
rejections, FMU calls, wall time in doStep per instance).
"""
from __future__ import annotations

import contextlib
import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["CosimError", "Network", "split_signal"]


#: Instability signature (module docstring): increments in a row and their growth factor.
UNSTABLE_WINDOW = 4
UNSTABLE_GROWTH = 1.2


@contextlib.contextmanager
def _stop_signals_held():
    """SIGINT and SIGTERM blocked for the block (taken right after it): for the steps that make
    or remove what a stopped run must not leave behind."""
    import signal
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


class CosimError(RuntimeError):
    """A co-simulation that cannot go on: a refused step that no smaller step fixes, an FMU
    error, or a bad network."""


def split_signal(signal: str) -> tuple[str, str]:
    """``"instance.variable.with.dots"`` → ``("instance", "variable.with.dots")``."""
    name, _, variable = signal.partition(".")
    if not name or not variable:
        raise ValueError(f"signal {signal!r}: expected '<instance>.<variable>'")
    return name, variable


@dataclass
class _Instance:
    name: str
    path: str
    parameters: dict
    md: object = None
    slave: object = None
    vr: dict = field(default_factory=dict)
    types: dict = field(default_factory=dict)
    inputs: list = field(default_factory=list)      # (vr, source instance, source vr) links
    grouped: list = field(default_factory=list)     # (source, [dst vrs], [source vrs])
    grouped_dst: list = field(default_factory=list)
    constants: list = field(default_factory=list)   # (vr, value)
    step_wall: float = 0.0
    calls: int = 0


class Network:
    """FMU instances and their connections; see the module docstring."""

    def __init__(self):
        self.instances: dict[str, _Instance] = {}
        self._links: list[tuple[str, str, str, str]] = []
        self._constants: list[tuple[str, str, float]] = []
        self._recorded: list[str] = []
        self.statistics: dict = {}
        self._observer = None

    # -- building --------------------------------------------------------------------------
    def add(self, name: str, fmu_path, parameters: dict | None = None) -> None:
        if not name or "." in name or name in self.instances:
            raise ValueError(f"instance name {name!r} must be new, non-empty and without '.'")
        self.instances[name] = _Instance(name, str(fmu_path), dict(parameters or {}))

    def connect(self, source: str, destination: str) -> None:
        self._links.append((*split_signal(source), *split_signal(destination)))

    def set_input(self, signal: str, value: float) -> None:
        self._constants.append((*split_signal(signal), float(value)))

    def record(self, signals) -> None:
        for s in signals:
            split_signal(s)
            self._recorded.append(s)

    # -- FMU plumbing ----------------------------------------------------------------------
    def _load(self, instance: _Instance, unzip_dirs: dict) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        md = read_model_description(instance.path)
        if md.coSimulation is None:
            raise CosimError(f"{instance.name}: {instance.path} is not a co-simulation FMU")
        if instance.path not in unzip_dirs:
            # the folder is known to run()'s cleanup before anything is unpacked into it (an
            # interrupt inside extract() left fmpy's own folder behind: found by
            # benchmarks/fuzz_scenes.py, two Ctrl-C 0.01 s apart into ridge ship --mode cosim)
            import tempfile
            with _stop_signals_held():   # a signal between making and recording would leave it
                unzip_dirs[instance.path] = tempfile.mkdtemp()
            extract(instance.path, unzipdir=unzip_dirs[instance.path])
        instance.md = md
        instance.vr = {v.name: v.valueReference for v in md.modelVariables}
        instance.types = {v.name: v.type for v in md.modelVariables}
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip_dirs[instance.path],
                          modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName=instance.name)
        slave.instantiate(loggingOn=False)
        instance.slave = slave

    def _vr(self, name: str, variable: str) -> int:
        inst = self.instances.get(name)
        if inst is None:
            raise ValueError(f"signal {name}.{variable}: no instance {name!r}; instances: "
                             f"{sorted(self.instances)}")
        if variable not in inst.vr:
            raise ValueError(f"signal {name}.{variable}: the FMU {inst.path} has no variable "
                             f"{variable!r}")
        return inst.vr[variable]

    def _set_parameters(self, inst: _Instance) -> None:
        for key, value in inst.parameters.items():
            vr = [self._vr(inst.name, key)]
            kind = inst.types[key]
            if kind == "Real":
                inst.slave.setReal(vr, [float(value)])
            elif kind == "Integer":
                inst.slave.setInteger(vr, [int(value)])
            elif kind == "Boolean":
                inst.slave.setBoolean(vr, [bool(value)])
            else:
                inst.slave.setString(vr, [str(value)])

    def _plan(self) -> None:
        for inst in self.instances.values():
            inst.inputs, inst.constants = [], []
        driven = set()
        for src, src_var, dst, dst_var in self._links:
            key = (dst, dst_var)
            if key in driven:
                raise ValueError(f"input {dst}.{dst_var} is driven twice")
            driven.add(key)
            self.instances[dst].inputs.append((self._vr(dst, dst_var), src,
                                               self._vr(src, src_var)))
        for dst, dst_var, value in self._constants:
            if (dst, dst_var) in driven:
                raise ValueError(f"input {dst}.{dst_var} is driven twice")
            driven.add((dst, dst_var))
            self.instances[dst].constants.append((self._vr(dst, dst_var), value))
        for inst in self.instances.values():
            groups: dict = {}
            for vr, src, svr in inst.inputs:
                groups.setdefault(src, ([], []))
                groups[src][0].append(vr)
                groups[src][1].append(svr)
            inst.grouped = [(src, d, sv) for src, (d, sv) in groups.items()]
            inst.grouped_dst = [vr for _, d, _ in inst.grouped for vr in d]
        self._record_vr = [(split_signal(s)[0], self._vr(*split_signal(s)))
                           for s in self._recorded]
        # per instance: the vrs other instances read from it
        self._exported = {name: sorted({svr for inst in self.instances.values()
                                        for _, src, svr in inst.inputs if src == name})
                          for name in self.instances}

    def _read_exports(self) -> dict:
        """{instance: {vr: value}} of every output some input reads."""
        out = {}
        for name, vrs in self._exported.items():
            values = self.instances[name].slave.getReal(vrs) if vrs else []
            out[name] = dict(zip(vrs, values))
        return out

    def _push(self, inst: _Instance, sources: dict) -> None:
        if inst.inputs:
            inst.slave.setReal([vr for vr, _, _ in inst.inputs],
                               [sources[src][svr] for _, src, svr in inst.inputs])

    def _push_live(self, inst: _Instance) -> None:
        """Set the inputs from the sources' outputs now (one getReal per source)."""
        if not inst.inputs:
            return
        values = []
        for src, dst_vrs, src_vrs in inst.grouped:
            values.extend(self.instances[src].slave.getReal(src_vrs))
        inst.slave.setReal(inst.grouped_dst, values)

    def _sample(self, t: float) -> list:
        row = [t]
        for name, vr in self._record_vr:
            row.append(self.instances[name].slave.getReal([vr])[0])
        return row

    # -- running ---------------------------------------------------------------------------
    def run(self, t_end: float, step: float, *, coupling: str = "gauss-seidel",
            extrapolation: bool = False, tolerance: float | None = None,
            monitor: dict | None = None, step_bounds: tuple | None = None, progress=None,
            stop=None, watch=None, t0: float = 0.0, observer=None) -> dict:
        """Initialise every FMU at ``t0`` and co-simulate to ``t_end`` (s); returns the recorded
        signals. ``step``: the fixed step, or the first step with ``tolerance``. ``monitor``:
        {signal: scale} of the error-controlled step; ``step_bounds``: its (min_step, max_step)
        s, either None for the default (step / 1024, 64 step). ``progress(t)`` is called after each
        accepted step; ``stop(row)`` (row: {recorded signal: value}) after each accepted step ends
        the run early when it returns True. ``watch``: {signal: scale} checked for instability
        (module docstring). ``observer(t, steps, network)`` is called once after the
        initialisation (steps = 0) and after each accepted step (steps: accepted so far), while
        the instances are live: it may read them (:meth:`serialized_state`), never step them."""
        if coupling not in ("gauss-seidel", "jacobi"):
            raise ValueError(f"coupling: {coupling!r} must be 'gauss-seidel' or 'jacobi'")
        if extrapolation and coupling != "jacobi":
            raise ValueError("extrapolation: only with coupling='jacobi' (Gauss–Seidel passes "
                             "the step-end values already)")
        if not (math.isfinite(step) and step > 0):
            raise ValueError(f"step = {step!r} s must be finite and > 0")
        if not (math.isfinite(t_end) and t_end > t0):
            raise ValueError(f"t_end = {t_end!r} s must be finite and > t0 = {t0}")
        if tolerance is not None:
            if not (math.isfinite(tolerance) and tolerance > 0):
                raise ValueError(f"tolerance = {tolerance!r} must be finite and > 0")
            if not monitor:
                raise ValueError("tolerance: give the monitored signals {signal: scale}")
        min_step, max_step = step_bounds if step_bounds is not None else (None, None)
        min_step = min_step if min_step is not None else step / 1024
        max_step = max_step if max_step is not None else step * 64
        unzip_dirs: dict = {}
        wall0 = _time.perf_counter()
        try:
            for inst in self.instances.values():
                self._load(inst, unzip_dirs)
            self._plan()
            self._initialize(t0, t_end)
            rows = [self._sample(t0)]
            self._observer = observer
            if observer is not None:
                observer(t0, 0, self)
            self._watch = [(s, *self._watch_vr(s), float(scale))
                           for s, scale in dict(watch or {}).items()]
            stats = self._loop(t0, t_end, step, coupling, extrapolation, tolerance,
                               monitor or {}, min_step, max_step, rows, progress, stop)
        finally:
            # a stop signal during the cleanup waits until it is done (a second Ctrl-C raised
            # at once would leave the instances and the unpacked FMUs)
            with _stop_signals_held():
                for inst in self.instances.values():
                    if inst.slave is not None:
                        try:
                            inst.slave.terminate()
                        except Exception:
                            pass
                        inst.slave.freeInstance()
                        inst.slave = None
                import shutil
                for d in unzip_dirs.values():
                    shutil.rmtree(d, ignore_errors=True)
        stats["wall_s"] = _time.perf_counter() - wall0
        self.statistics = stats
        data = np.asarray(rows, dtype=float)
        return {key: data[:, i].copy() for i, key in enumerate(["time"] + self._recorded)}

    def _initialize(self, t0, t_end) -> None:
        for inst in self.instances.values():
            inst.slave.setupExperiment(startTime=t0, stopTime=t_end)
            self._set_parameters(inst)
            inst.slave.enterInitializationMode()
            for vr, value in inst.constants:
                inst.slave.setReal([vr], [value])
        # First sweep in order, each instance fed only by sources already swept (their outputs
        # are computed from set inputs; reading an unswept one would initialise it from input
        # start values, e.g. a ridge at a hull pose of 0); the second sweep feeds everyone.
        ready: set[str] = set()
        for inst in self.instances.values():
            groups = [g for g in inst.grouped if g[0] in ready]
            if groups:
                values = []
                for src, _, src_vrs in groups:
                    values.extend(self.instances[src].slave.getReal(src_vrs))
                inst.slave.setReal([vr for _, d, _ in groups for vr in d], values)
            ready.add(inst.name)
        for inst in self.instances.values():
            self._push_live(inst)
        for inst in self.instances.values():
            inst.slave.exitInitializationMode()

    def _do_step(self, inst, t, h) -> bool:
        from fmpy.fmi1 import FMICallException
        w = _time.perf_counter()
        try:
            inst.slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            ok = True
        except FMICallException as exc:
            if exc.status != 2:  # not a Discard: the instance is gone
                raise CosimError(f"{inst.name}: doStep from t = {t} s by {h} s failed with "
                                 f"status {exc.status}") from None
            ok = False
        inst.step_wall += _time.perf_counter() - w
        inst.calls += 1
        return ok

    def _step(self, t, h, coupling, extrapolation, history) -> bool:
        """One communication step of every instance; False if any instance refused."""
        if coupling == "gauss-seidel":
            for inst in self.instances.values():
                self._push_live(inst)
                if not self._do_step(inst, t, h):
                    return False
            return True
        sources = self._read_exports()
        if extrapolation and len(history) >= 2:
            (t1, prev), (t2, now) = history[-2], history[-1]
            factor = h / (t2 - t1)
            sources = {name: {vr: now[name][vr] + factor * (now[name][vr] - prev[name][vr])
                              for vr in values} for name, values in sources.items()}
        for inst in self.instances.values():
            self._push(inst, sources)
        for inst in self.instances.values():
            if not self._do_step(inst, t, h):
                return False
        return True

    def _watch_vr(self, signal):
        name, variable = split_signal(signal)
        return name, self._vr(name, variable)

    def _check_stability(self, history: dict, t: float) -> None:
        """Raise CosimError when a watched signal oscillates, growing, at the step scale."""
        w = UNSTABLE_WINDOW
        for signal, name, vr, scale in self._watch:
            values = history.setdefault(signal, [])
            values.append(self.instances[name].slave.getReal([vr])[0])
            del values[:-(3 * w + 1)]
            if not math.isfinite(values[-1]):
                raise CosimError(f"unstable: {signal} = {values[-1]} at t = {t:.6g} s")
            d = np.diff(values)
            if d.size >= w:
                last = d[-w:]
                if (np.count_nonzero(last[1:] * last[:-1] < 0.0) >= 2
                        and np.abs(last).max() >= scale):
                    raise CosimError(
                        f"unstable: {signal} jumps back and forth by up to "
                        f"{np.abs(last).max():.3g} per step (its scale: {scale:g}) at "
                        f"t = {t:.6g} s: the communication step is too large for this "
                        f"coupling (reduce it, or use the error-controlled step)")
            if d.size < 3 * w:
                continue
            d = d.reshape(3, w)
            peaks = np.abs(d).max(axis=1)
            oscillating = all(np.any(row[1:] * row[:-1] < 0.0) for row in d)
            growing = np.all(peaks[1:] >= UNSTABLE_GROWTH * peaks[:-1])
            if oscillating and growing and peaks[-1] >= 0.01 * scale:
                raise CosimError(
                    f"unstable: {signal} oscillates within a few steps and its swing grew "
                    f"{peaks[-1] / peaks[0]:.3g}-fold in {2 * w} steps, to {peaks[-1]:.3g} per "
                    f"step at t = {t:.6g} s: the communication step is too large for this "
                    f"coupling (reduce it, or use the error-controlled step)")

    def _corrector_error(self, states, owners, monitor_vr, scales, t, h) -> float:
        """Coupling error of the step just taken (module docstring): re-step the owners of the
        monitored signals from ``states`` with the step-end inputs; the owners are left in the
        state of the step taken."""
        def monitored():
            return np.array([self.instances[n].slave.getReal([vr])[0]
                             for n, vr, _ in monitor_vr])
        predicted = monitored()
        taken = {name: self.instances[name].slave.getFMUstate() for name in owners}
        try:
            for name in owners:
                inst = self.instances[name]
                inst.slave.setFMUstate(states[name])
                self._push_live(inst)
                if not self._do_step(inst, t, h):
                    return math.inf
            corrected = monitored()
        finally:
            for name in owners:
                self.instances[name].slave.setFMUstate(taken[name])
                self.instances[name].slave.freeFMUstate(taken[name])
        return float(np.max(np.abs(corrected - predicted) / (h * scales)))

    def value(self, signal: str) -> float:
        """The Real variable ``signal`` ("instance.variable") now (while :meth:`run` runs)."""
        name, variable = split_signal(signal)
        return float(self.instances[name].slave.getReal([self._vr(name, variable)])[0])

    def serialized_state(self, name: str) -> bytes:
        """The FMU state of instance ``name`` now (fmi2GetFMUstate, fmi2SerializeFMUstate, the
        state freed again): the bytes its FMU defines (the ridge FMU: an npz archive of its DEM
        state). Only while :meth:`run` runs, e.g. from its observer."""
        slave = self.instances[name].slave
        if slave is None:
            raise CosimError(f"{name}: serialized_state needs a running instance")
        state = slave.getFMUstate()
        try:
            return slave.serializeFMUstate(state)
        finally:
            slave.freeFMUstate(state)

    def _states(self):
        return {name: inst.slave.getFMUstate() for name, inst in self.instances.items()}

    def _restore(self, states):
        for name, inst in self.instances.items():
            inst.slave.setFMUstate(states[name])

    def _free(self, states):
        for name, inst in self.instances.items():
            inst.slave.freeFMUstate(states[name])

    def _loop(self, t0, t_end, step, coupling, extrapolation, tolerance, monitor, min_step,
              max_step, rows, progress, stop) -> dict:
        t, h = t0, step
        accepted = rejected = 0
        history = [(t0, self._read_exports())] if extrapolation else []
        monitor_vr = [(*split_signal(s), scale) for s, scale in monitor.items()]
        monitor_vr = [(name, self._vr(name, var), scale) for name, var, scale in monitor_vr]
        owners = sorted({name for name, _, _ in monitor_vr})
        scales = np.array([s for *_, s in monitor_vr]) if monitor_vr else np.zeros(0)
        steps_h = []
        watched: dict = {}
        while t < t_end - 1e-12 * max(1.0, abs(t_end)):
            h = min(h, t_end - t)
            states = self._states() if tolerance is not None else None
            ok = self._step(t, h, coupling, extrapolation, history)
            if tolerance is None:
                if not ok:
                    raise CosimError(f"an FMU refused the step from t = {t} s by {h} s "
                                     f"(fixed step: nothing to retry with)")
                t = t + h
            else:
                error = math.inf
                if ok:
                    error = self._corrector_error(states, owners, monitor_vr, scales, t, h)
                if ok and error <= tolerance:
                    t = t + h
                    self._free(states)
                    grow = 2.0 if error == 0.0 else min(2.0, max(0.5, 0.8 * tolerance / error))
                    steps_h.append(h)
                    h = min(max_step, h * grow)
                else:
                    self._restore(states)
                    self._free(states)
                    rejected += 1
                    if h <= min_step * (1 + 1e-9):
                        raise CosimError(
                            f"the step from t = {t} s was refused or too inaccurate at the "
                            f"smallest step {min_step} s (error {error:.3g}, tolerance {tolerance:g})")
                    shrink = 0.5 if not math.isfinite(error) else max(
                        0.25, min(0.5, 0.8 * tolerance / error))
                    h = max(min_step, h * shrink)
                    continue
            accepted += 1
            if tolerance is None:  # the error-controlled step shrinks instead
                self._check_stability(watched, t)
            if extrapolation:
                history.append((t, self._read_exports()))
                history = history[-2:]
            rows.append(self._sample(t))
            if self._observer is not None:
                self._observer(t, accepted, self)
            if progress is not None:
                progress(t)
            if stop is not None and stop(dict(zip(self._recorded, rows[-1][1:]))):
                break
        return dict(accepted_steps=accepted, rejected_steps=rejected,
                    fmu_calls={n: i.calls for n, i in self.instances.items()},
                    do_step_wall_s={n: i.step_wall for n, i in self.instances.items()},
                    mean_step=float(np.mean(steps_h)) if steps_h else step)
