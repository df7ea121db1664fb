"""Modelica-style component base: connectors, ports, parameters and a step.

A component is a plain Python class that declares

* ``ports`` — named connections, each either a scalar :class:`Variable` or a
  :class:`Connector` (a group of variables, like a Modelica connector class such
  as a rigid-body state bus or a wrench), with causality ``"input"`` or ``"output"``;
* ``parameters`` — named, unit-carrying, range-checked constants;
* ``initialize(t0)`` and ``step(t, dt)``.

Signals are addressed by flat names: ``"<port>.<variable>"`` for connector ports
(FMI structured naming), ``"<port>"`` for scalar ports.  The same class runs in the
monolithic system and, through ``fmu_ridge``/``models.fmu`` adapters, inside its FMU.

Causality (Modelica ``GenerationOfFMUs`` recipe): the ship rigid body owns the
states (forces in, pose/velocity/acceleration out); every other component is a
force element (pose/velocity in, force/moment out).  A force element computes its
outputs from the inputs present when ``step`` is called.

Contract every component keeps (the FMU adapter and co-simulation masters rely on it):

* ``get_state()`` / ``set_state(state)``: the complete internal state needed to continue
  bit-identically, as a flat dict of numpy arrays and Python scalars/strings (no objects);
  the base class covers ``values`` (every signal) and ``time``; a component with more state
  extends both.
* ``evaluate()``: recompute the outputs from the current inputs without advancing time (direct
  feedthrough).  ``direct_feedthrough`` tells whether any output depends on an input at the
  same instant; ``output_dependencies()`` lists, per output, the inputs it depends on (FMI
  ``ModelStructure``): by default the inputs of ``feedthrough_inputs`` (every input when None)
  for every output when ``direct_feedthrough``, none otherwise.  A force element declares only
  the inputs it reads (its pose and velocity, not the accelerations), so that a host sees no
  algebraic loop through the rigid body's accelerations, which depend on the forces.
* ``step(t, dt)`` returning False leaves the state unchanged (``get_state()`` before and after
  are equal), so a master may retry with a smaller step.
* ``resource_parameters``: names of ``str`` parameters that are file paths; a relative path is
  relative to the current directory, inside an FMU to the FMU's ``resources`` folder (the
  adapter resolves it before constructing the component).
"""
from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np


@dataclass(frozen=True)
class Variable:
    """One real-valued signal. ``unit`` is an SI unit string (FMI ``unit`` attribute);
    ``low``/``high`` its physical range (FMI ``min``/``max``; an FMU refuses a step with an
    input outside it, fmi2Discard naming the input)."""

    name: str
    unit: str = ""
    description: str = ""
    start: float = 0.0
    low: float = -math.inf
    high: float = math.inf


@dataclass(frozen=True)
class Connector:
    """A named group of variables that always travel together (Modelica connector)."""

    name: str
    variables: tuple[Variable, ...]
    description: str = ""


def _v(name, unit, description, low=-math.inf, high=math.inf):
    return Variable(name, unit, description, low=low, high=high)


#: m/s: the largest speed of a ship's CG any component accepts (the physical range of a scene's
#: ship.initial_velocity, dem_core.config.scene); a faster input is refused as a blown-up coupling.
MAX_SPEED = 100.0


#: Rigid-body state bus: pose of the CG in the world frame (x along course, z up),
#: Tait-Bryan angles (roll about x, pitch about y, yaw about z; z-y-x order; pitch in
#: [-pi/2, pi/2]), velocities of the CG in the world frame (at most MAX_SPEED), angular
#: velocity in the world frame, and accelerations.
RIGID_BODY_STATE = Connector(
    "RigidBodyState",
    (
        _v("x", "m", "CG position x (world)"),
        _v("y", "m", "CG position y (world)"),
        _v("z", "m", "CG position z (world, up)"),
        _v("roll", "rad", "roll angle about x"),
        _v("pitch", "rad", "pitch angle about y (bow down positive, right-hand rule about +y)",
           -math.pi / 2, math.pi / 2),
        _v("yaw", "rad", "yaw angle about z"),
        _v("vx", "m/s", "CG velocity x (world)", -MAX_SPEED, MAX_SPEED),
        _v("vy", "m/s", "CG velocity y (world)", -MAX_SPEED, MAX_SPEED),
        _v("vz", "m/s", "CG velocity z (world)", -MAX_SPEED, MAX_SPEED),
        _v("wx", "rad/s", "angular velocity x (world)"),
        _v("wy", "rad/s", "angular velocity y (world)"),
        _v("wz", "rad/s", "angular velocity z (world)"),
        _v("ax", "m/s2", "CG acceleration x (world)"),
        _v("ay", "m/s2", "CG acceleration y (world)"),
        _v("az", "m/s2", "CG acceleration z (world)"),
        _v("alpha_x", "rad/s2", "angular acceleration x (world)"),
        _v("alpha_y", "rad/s2", "angular acceleration y (world)"),
        _v("alpha_z", "rad/s2", "angular acceleration z (world)"),
    ),
    "pose, velocity and acceleration of a rigid body's centre of gravity",
)

#: Force and moment acting on a rigid body: force in world axes, moment about the
#: body's CG in world axes.
WRENCH = Connector(
    "Wrench",
    (
        _v("fx", "N", "force x (world)"),
        _v("fy", "N", "force y (world)"),
        _v("fz", "N", "force z (world)"),
        _v("mx", "N.m", "moment about the CG, x (world)"),
        _v("my", "N.m", "moment about the CG, y (world)"),
        _v("mz", "N.m", "moment about the CG, z (world)"),
    ),
    "force and moment about the centre of gravity, world axes",
)


@dataclass(frozen=True)
class Port:
    name: str
    kind: Variable | Connector
    causality: str  # "input" | "output"
    description: str = ""

    def __post_init__(self):
        if self.causality not in ("input", "output"):
            raise ValueError(f"port {self.name!r}: causality must be 'input' or 'output'")

    def signal_names(self) -> list[str]:
        if isinstance(self.kind, Connector):
            return [f"{self.name}.{v.name}" for v in self.kind.variables]
        return [self.name]

    def signals(self) -> list[tuple[str, Variable]]:
        if isinstance(self.kind, Connector):
            return [(f"{self.name}.{v.name}", v) for v in self.kind.variables]
        return [(self.name, self.kind)]


@dataclass(frozen=True)
class Parameter:
    """A constant set before initialisation. ``low``/``high`` bound the allowed range
    (inclusive); ``type`` is ``float``, ``int``, ``bool`` or ``str`` (e.g. a file path)."""

    name: str
    default: float | int | bool | str
    unit: str = ""
    description: str = ""
    low: float = -math.inf
    high: float = math.inf
    type: type = float

    def validate(self, value):
        if self.type is str:
            if not isinstance(value, str):
                raise ValueError(f"parameter {self.name!r} must be a string, got {value!r}")
            return value
        if self.type is bool:
            if not isinstance(value, (bool, int)):
                raise ValueError(f"parameter {self.name!r} must be true/false, got {value!r}")
            return bool(value)
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"parameter {self.name!r} [{self.unit}] must be a number, got {value!r}") from None
        if not math.isfinite(number) or not (self.low <= number <= self.high):
            raise ValueError(
                f"parameter {self.name!r} [{self.unit}] = {value!r} is outside the allowed range "
                f"[{self.low}, {self.high}]"
            )
        if self.type is int:
            if number != int(number):
                raise ValueError(f"parameter {self.name!r} must be an integer, got {value!r}")
            return int(number)
        return number


class Component(abc.ABC):
    """Base class. Subclasses set ``ports``/``parameters`` and implement ``step``."""

    ports: ClassVar[tuple[Port, ...]] = ()
    parameters: ClassVar[tuple[Parameter, ...]] = ()
    description: ClassVar[str] = ""
    #: True when an output depends on an input at the same instant (force elements).
    direct_feedthrough: ClassVar[bool] = True
    #: The inputs the outputs depend on at the same instant when not every input (a force
    #: element reads its hull's pose and velocity, not the accelerations); None = every input.
    feedthrough_inputs: ClassVar[tuple[str, ...] | None] = None
    #: Names of ``str`` parameters that are file paths.  Outside an FMU a relative path is
    #: relative to the current directory; inside one, the FMU adapter resolves it against the
    #: FMU's ``resources`` folder before constructing the component.
    resource_parameters: ClassVar[tuple[str, ...]] = ()

    def __init__(self, **params):
        known = {p.name: p for p in self.parameters}
        unknown = sorted(set(params) - set(known))
        if unknown:
            raise ValueError(
                f"{type(self).__name__}: unknown parameter(s) {unknown}; known: {sorted(known)}"
            )
        self.p = {name: par.validate(params.get(name, par.default)) for name, par in known.items()}
        self.values: dict[str, float] = {}
        for port in self.ports:
            for name, var in port.signals():
                self.values[name] = float(var.start)
        self.time = 0.0

    # -- signal access ---------------------------------------------------------------
    @classmethod
    def signals(cls, causality: str | None = None) -> list[tuple[str, Variable]]:
        out = []
        for port in cls.ports:
            if causality is None or port.causality == causality:
                out.extend(port.signals())
        return out

    @classmethod
    def output_dependencies(cls) -> dict[str, tuple[str, ...]]:
        """Per output, the inputs it depends on at the same instant (FMI ModelStructure)."""
        if not cls.direct_feedthrough:
            inputs = ()
        elif cls.feedthrough_inputs is None:
            inputs = tuple(cls.input_names())
        else:
            unknown = sorted(set(cls.feedthrough_inputs) - set(cls.input_names()))
            if unknown:
                raise ValueError(f"{cls.__name__}.feedthrough_inputs: no input(s) {unknown}")
            inputs = tuple(n for n in cls.input_names() if n in cls.feedthrough_inputs)
        return {name: inputs for name in cls.output_names()}

    @classmethod
    def input_names(cls) -> list[str]:
        return [n for n, _ in cls.signals("input")]

    @classmethod
    def output_names(cls) -> list[str]:
        return [n for n, _ in cls.signals("output")]

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __setitem__(self, name: str, value: float) -> None:
        if name not in self.values:
            raise KeyError(f"{type(self).__name__} has no signal {name!r}")
        self.values[name] = float(value)

    def set_inputs(self, **values: float) -> None:
        """Set inputs by flat name; dots may be written as double underscores."""
        for key, value in values.items():
            self[key.replace("__", ".")] = value

    def get_port(self, port: str) -> dict[str, float]:
        """All variables of one connector port as {variable: value}."""
        prefix = port + "."
        return {k[len(prefix):]: v for k, v in self.values.items() if k.startswith(prefix)}

    def set_port(self, port: str, values: dict[str, float]) -> None:
        for k, v in values.items():
            self[f"{port}.{k}"] = v

    # -- state -----------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything needed to continue bit-identically: here every signal value (key
        ``"values"``, an array in ``values`` order) and ``"time"``; subclasses extend it."""
        return {"values": np.array(list(self.values.values()), dtype=float), "time": float(self.time)}

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state` (of an instance with the same parameters)."""
        values = np.asarray(state["values"], dtype=float)
        if values.shape != (len(self.values),):
            raise ValueError(f"{type(self).__name__}.set_state: 'values' has shape {values.shape}, "
                             f"expected ({len(self.values)},)")
        for name, value in zip(self.values, values.tolist()):
            self.values[name] = value
        self.time = float(state["time"])

    # -- behaviour -------------------------------------------------------------------
    def evaluate(self) -> None:
        """Recompute the outputs from the current inputs without advancing time (direct
        feedthrough).  The default does nothing (outputs depend on the state only)."""

    def initialize(self, t0: float = 0.0) -> None:
        """Prepare for a run starting at ``t0`` and compute the initial outputs."""
        self.time = t0

    #: Why the last step was refused, when the component knows (the FMU adapter logs it).
    refusal_reason: str | None = None

    @abc.abstractmethod
    def step(self, t: float, dt: float) -> bool:
        """Advance from ``t`` to ``t + dt`` using the current inputs; update outputs.
        Return False to refuse the step (the FMU reports fmi2Discard); a refused step leaves
        the state unchanged."""
