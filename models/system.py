"""A small monolithic system runner for :class:`~models.component.Component` instances.

It knows nothing of ships or ice: named component instances, connections between their
signals, a fixed communication step ``h`` and a Gauss–Seidel sweep per step.  It is the
reference the FMU co-simulations are compared with (same classes, no FMU boundary).

* ``connect("ship.state", "ice.hull")`` joins two connector ports of the same connector type
  variable by variable; ``connect("prop.thrust", "x.u")`` joins two scalar signals.
  A signal is named ``"<instance>.<port>[.<variable>]"``.
* Order of a step (Gauss–Seidel): components that own states (class attribute
  ``owns_state = True``, the rigid body) first, then the force elements, each in the order
  they were added; before each component steps, its connected inputs are copied from the
  current outputs of their sources.  A force element thus sees the state at ``t + h`` and
  the body, at its next step, the forces computed from that state (one force evaluation per
  step, as in a co-simulation).
* ``set_input(signal, value_or_function_of_t)`` drives an unconnected input.
* ``record(signals)`` chooses what is sampled after initialisation and after every step;
  ``run(t_end)`` returns a :class:`dem_core.io.results.RunResult` (a mapping of numpy arrays:
  key ``"time"`` plus each signal) that :func:`write_csv` writes atomically.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Callable, Iterable

import numpy as np

from dem_core.io.results import RunResult, write_result_csv
from dem_core.engine.effects import EFFECTS
from models.component import Component, Connector


class System:
    """Named components, connections, fixed step ``h`` [s] and a recorder; see module docstring."""

    def __init__(self, h: float):
        if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
            raise ValueError(f"h = {h!r} [s] must be a finite step > 0")
        self.h = float(h)
        self.components: dict[str, Component] = {}
        self._links: dict[tuple[str, str], tuple[str, str]] = {}  # (dst, signal) -> (src, signal)
        self._drivers: dict[tuple[str, str], float | Callable[[float], float]] = {}
        self._recorded: list[str] = []
        self._samples: list[list[float]] | None = None  # set by initialize()
        self.time = 0.0

    # -- building ------------------------------------------------------------------------
    def add(self, name: str, component: Component) -> Component:
        if not name or "." in name:
            raise ValueError(f"component name {name!r} must be non-empty and contain no '.'")
        if name in self.components:
            raise ValueError(f"component name {name!r} is already used")
        if not isinstance(component, Component):
            raise ValueError(f"component {name!r} must be a models.component.Component")
        self.components[name] = component
        return component

    def _split(self, signal: str) -> tuple[str, str]:
        name, _, rest = signal.partition(".")
        if name not in self.components or not rest:
            raise ValueError(f"signal {signal!r}: expected '<component>.<port>[.<variable>]' with a "
                             f"component among {sorted(self.components)}")
        return name, rest

    def _port(self, component: Component, port_name: str):
        for port in component.ports:
            if port.name == port_name:
                return port
        return None

    def connect(self, source: str, destination: str) -> None:
        """Connect an output (connector port or scalar signal) to an input of the same shape."""
        src_name, src_sig = self._split(source)
        dst_name, dst_sig = self._split(destination)
        src, dst = self.components[src_name], self.components[dst_name]
        src_port, dst_port = self._port(src, src_sig), self._port(dst, dst_sig)
        if src_port is not None and dst_port is not None and isinstance(src_port.kind, Connector):
            if src_port.causality != "output" or dst_port.causality != "input":
                raise ValueError(f"connect {source!r} -> {destination!r}: needs output -> input ports")
            if src_port.kind != dst_port.kind:
                raise ValueError(f"connect {source!r} -> {destination!r}: connector types differ "
                                 f"({src_port.kind.name} vs {dst_port.kind.name})")
            for var in src_port.kind.variables:
                self._link(src_name, f"{src_sig}.{var.name}", dst_name, f"{dst_sig}.{var.name}")
            return
        if src_sig not in src.output_names():
            raise ValueError(f"connect: {source!r} is not an output signal of {src_name!r}")
        if dst_sig not in dst.input_names():
            raise ValueError(f"connect: {destination!r} is not an input signal of {dst_name!r}")
        self._link(src_name, src_sig, dst_name, dst_sig)

    def _link(self, src_name, src_sig, dst_name, dst_sig):
        key = (dst_name, dst_sig)
        if key in self._links or key in self._drivers:
            raise ValueError(f"input {dst_name}.{dst_sig} is already driven")
        self._links[key] = (src_name, src_sig)

    def set_input(self, signal: str, value: float | Callable[[float], float]) -> None:
        """Drive an unconnected input with a constant or a function of time t [s]."""
        name, sig = self._split(signal)
        if sig not in self.components[name].input_names():
            raise ValueError(f"set_input: {signal!r} is not an input signal")
        if (name, sig) in self._links:
            raise ValueError(f"set_input: {signal!r} is connected to an output")
        self._drivers[(name, sig)] = value

    def record(self, signals: Iterable[str]) -> None:
        for signal in signals:
            name, sig = self._split(signal)
            if sig not in self.components[name].values:
                raise ValueError(f"record: {signal!r} is not a signal of {name!r}")
            self._recorded.append(signal)

    # -- running -------------------------------------------------------------------------
    def order(self) -> list[str]:
        names = list(self.components)
        owners = [n for n in names if getattr(self.components[n], "owns_state", False)]
        return owners + [n for n in names if n not in owners]

    def _plan(self) -> None:
        """Per component: its linked inputs as (signal, source values dict, source signal)
        and its driven inputs, so a step does no searching."""
        self._inputs = {name: [] for name in self.components}
        self._driven = {name: [] for name in self.components}
        for (dst, sig), (src, src_sig) in self._links.items():
            self._inputs[dst].append((sig, self.components[src].values, src_sig))
        for (dst, sig), value in self._drivers.items():
            self._driven[dst].append((sig, value))

    def _pull_inputs(self, name: str, t: float) -> None:
        values = self.components[name].values
        for sig, source, src_sig in self._inputs[name]:
            values[sig] = source[src_sig]
        for sig, value in self._driven[name]:
            values[sig] = float(value(t) if callable(value) else value)

    def _sample(self) -> list[float]:
        out = [self.time]
        for signal in self._recorded:
            name, sig = signal.split(".", 1)
            out.append(self.components[name].values[sig])
        return out

    def initialize(self, t0: float = 0.0) -> None:
        """Initialise in Gauss–Seidel order, twice, so every component starts from its
        sources' initial outputs (the body's initial accelerations include the forces)."""
        self.time = float(t0)
        self._plan()
        self._order = self.order()
        for _ in range(2):
            for name in self._order:
                self._pull_inputs(name, self.time)
                self.components[name].initialize(self.time)
        self._samples = [self._sample()]

    def sample(self) -> list[float]:
        """The current row: time and every recorded signal (as :meth:`results` holds them)."""
        return self._sample()

    def do_step(self, record: bool = True) -> None:
        """One step of h; ``record=False`` leaves it out of :meth:`results` (a caller that keeps
        its own rows with :meth:`sample`)."""
        if self._samples is None:
            raise RuntimeError("System.do_step: call initialize() first")
        t = self.time
        for name in self._order:
            # state owners step from t; force elements then evaluate at the new time t + h
            owner = getattr(self.components[name], "owns_state", False)
            self._pull_inputs(name, t if owner else t + self.h)
            if not self.components[name].step(t, self.h):
                raise RuntimeError(f"component {name!r} refused the step at t = {t} s "
                                   f"(non-finite or out-of-range input)")
        self.time = t + self.h
        if record:
            self._samples.append(self._sample())

    def run(self, t_end: float, t0: float = 0.0) -> RunResult:
        """Initialise at t0 and step with h until t_end [s]; return the recorded signals
        (:meth:`results`)."""
        if not (math.isfinite(t_end) and t_end >= t0):
            raise ValueError(f"t_end = {t_end!r} [s] must be finite and >= t0 = {t0}")
        self.initialize(t0)
        steps = int(round((t_end - t0) / self.h))
        for _ in range(steps):
            self.do_step()
        return self.results()

    def results(self) -> RunResult:
        """The samples so far: column ``"time"`` [s] plus each recorded signal (SI units)."""
        return RunResult.from_rows(["time"] + self._recorded, self._samples, dict(step=self.h))


def write_csv(results: Mapping[str, np.ndarray], path, columns: dict[str, str] | None = None) -> None:
    """Write recorded results (:meth:`System.run`'s) to CSV atomically at full precision (each
    value as ``repr(float)``, :func:`dem_core.io.results.write_result_csv`); ``columns`` maps CSV
    column -> result key (default: all keys as recorded)."""
    columns = columns or {key: key for key in results}
    missing = [key for key in columns.values() if key not in results]
    if missing:
        raise ValueError(f"write_csv: no recorded signal(s) {missing}")
    write_result_csv(path, RunResult({name: results[key] for name, key in columns.items()}),
                     digits=None)


# -- the ship system ---------------------------------------------------------------------------
#: scene effect (a name of the registry :data:`dem_core.engine.effects.EFFECTS`) -> the ship-system
#: component instances (of :func:`assemble_ship_system`) it calls for in a ship scene; an effect
#: not listed (buoyancy, drag, damping, ...) builds no ship component (the DEM's only)
EFFECT_COMPONENTS: dict[str, tuple[str, ...]] = {
    "gravity": ("gravity",),
    "ridge_contact": ("ridge",),
    "level_ice": ("level_ice",),
    "propeller": ("propeller",),
    "hydrostatics": ("hydrostatics",),
    "open_water_resistance": ("open_water",),
}
assert all(e in EFFECTS and "ship" in EFFECTS[e].kinds for e in EFFECT_COMPONENTS), \
    "EFFECT_COMPONENTS names an effect the registry does not give ship scenes"
#: ship-system component instance -> the scene effect that calls for it
SHIP_COMPONENT_EFFECTS: dict[str, str] = {component: effect
                                          for effect, components in EFFECT_COMPONENTS.items()
                                          for component in components}
#: Effects the ship assembly understands: its component instances, as
#: :data:`EFFECT_COMPONENTS` names them.
SHIP_EFFECTS = frozenset(SHIP_COMPONENT_EFFECTS)
#: The rigid body's parameters without ``hydrostatics``: no buoyancy, so heave and pitch are held
#: and gravity is off (surge only). The one statement of the rule: this assembly and the ship
#: system of a scene (``ridge_cosim.ship_system.describe_ship_system``) both take it.
HELD_WITHOUT_HYDROSTATICS = {"free_heave": False, "free_pitch": False, "g": 0.0}


def assemble_ship_system(effects: Iterable[str], params: dict | None = None, *, h: float = 0.01,
                         components: dict[str, Component] | None = None) -> System:
    """Build a ship system with only the components the listed ``effects`` need.

    Instances (created only when needed, connected to the body's port of the same name):

    * ``ship``: :class:`~models.rigid_body.ShipRigidBody` (always).  Without ``hydrostatics``
      there is no buoyancy, so heave and pitch are held and gravity is off (surge only);
      with it, gravity acts (``gravity`` is implied).
    * ``hydrostatics``: ``models.hydrostatics.Hydrostatics`` (hull engineer's component).
    * ``level_ice``: :class:`~models.level_ice.FittedIceResistance` (Table 9 default) or, with
      ``params["level_ice_model"] = "lindqvist"``, :class:`~models.level_ice.LevelIceResistance`.
    * ``open_water``: :class:`~models.open_water.OpenWaterResistance`, only when ``open_water``
      is listed (scene effect ``open_water_resistance``; the fitted level-ice curve already
      includes open water). No effect, no component: ``effects = []`` gives the bare body.
    * ``propeller``: :class:`~models.propeller.Propeller`; its rate ``params["n"]`` [rev/s]
      (default: the Table 9 self-propulsion rate at 0.37 m/s) drives input ``propeller.n``.
    * ``ridge``: the caller passes the instance in ``components["ridge"]`` (a force element
      with input ``hull`` and output ``force``, e.g. the ridge FMU's component).

    ``params`` maps an instance name to its constructor parameters (``{"ship": {...}}``);
    ``components`` supplies ready instances that replace the default ones.
    """
    from models.level_ice import FittedIceResistance, LevelIceResistance
    from models.open_water import OpenWaterResistance
    from models.propeller import Propeller
    from models.rigid_body import ShipRigidBody

    effects = set(effects)
    unknown = sorted(effects - SHIP_EFFECTS)
    if unknown:
        raise ValueError(f"effects: unknown {unknown}; known: {sorted(SHIP_EFFECTS)}")
    params = dict(params or {})
    components = dict(components or {})
    known_keys = {"ship", "hydrostatics", "level_ice", "open_water", "propeller", "level_ice_model", "n"}
    bad = sorted(set(params) - known_keys)
    if bad:
        raise ValueError(f"params: unknown key(s) {bad}; known: {sorted(known_keys)}")

    system = System(h)
    ship_params = dict(params.get("ship", {}))
    if "hydrostatics" not in effects:
        for key, value in HELD_WITHOUT_HYDROSTATICS.items():
            ship_params.setdefault(key, value)
    system.add("ship", components.pop("ship", None) or ShipRigidBody(**ship_params))

    def force_element(name, factory):
        element = components.pop(name, None) or factory(**params.get(name, {}))
        system.add(name, element)
        system.connect("ship.state", f"{name}.hull")
        system.connect(f"{name}.force", f"ship.{name}")

    if "hydrostatics" in effects:
        factory = None
        if "hydrostatics" not in components:
            from models.hydrostatics import Hydrostatics as factory
        force_element("hydrostatics", factory)
    if "level_ice" in effects:
        model = params.get("level_ice_model", "fitted")
        if model not in ("fitted", "lindqvist"):
            raise ValueError(f"params['level_ice_model'] = {model!r} must be 'fitted' or 'lindqvist'")
        force_element("level_ice", FittedIceResistance if model == "fitted" else LevelIceResistance)
    if "open_water" in effects:
        force_element("open_water", OpenWaterResistance)
    if "propeller" in effects:
        force_element("propeller", Propeller)
        if "n" in params:
            rate = params["n"]
        else:
            from models.propeller import self_propulsion_rate_table9
            rate = self_propulsion_rate_table9()
        system.set_input("propeller.n", rate)
    if "ridge" in effects:
        if "ridge" not in components:
            raise ValueError("effects include 'ridge': pass the ridge force element as components['ridge']")
        force_element("ridge", None)
    if components:
        raise ValueError(f"components: {sorted(components)} are not used by effects {sorted(effects)}")
    return system
