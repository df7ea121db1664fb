"""Interfaces of the ship components (Modelica: ``Translational.Interfaces``): the connectors,
the standard ports and the partial bases a new force element builds on.

- Connectors: :data:`RIGID_BODY_STATE` (the ship CG's state, world frame) and :data:`WRENCH`
  (force and moment at the CG) from :mod:`models.component`.
- Ports every resistance element has: :data:`HULL_STATE_PORT` (input), :data:`RESISTANCE_FORCE_PORT`
  (the wrench output) and :data:`RESISTANCE_PORT` (R itself, N), and the parameter
  :data:`V_EPS_PARAMETER` of the smooth sign.
- :class:`ForceElement`: the partial base of every element with direct feedthrough (its
  ``evaluate``, ``initialize`` and ``step``); :class:`SurgeResistance`: the partial base of a resistance R(v) along the ship's surge axis
  (level ice, open water, a user curve). Sign convention: R > 0 opposes forward motion, the
  surge force is fx = -R, R(-v) = -R(v) through :func:`smooth_sign` (see :mod:`models.level_ice`).

A new element is a subclass with ``ports``, ``parameters`` and ``resistance(v)``
(:class:`models.open_water.OpenWaterResistance` is a short example), listed in
:mod:`models.fmu_catalog` to become an FMU.
"""
from __future__ import annotations

import abc
import math

from models.component import RIGID_BODY_STATE, WRENCH, Component, Parameter, Port, Variable

__all__ = ["RIGID_BODY_STATE", "WRENCH", "DEFAULT_V_EPS", "smooth_sign", "HULL_STATE_PORT",
           "RESISTANCE_FORCE_PORT", "RESISTANCE_PORT", "V_EPS_PARAMETER", "ForceElement",
           "SurgeResistance"]

#: Default velocity scale of the sign regularisation tanh(v / v_eps) [m/s].
DEFAULT_V_EPS = 0.01


def smooth_sign(v: float, v_eps: float) -> float:
    """tanh(v / v_eps): a continuous sign of ``v`` [-] (``v_eps`` > 0 in m/s)."""
    return math.tanh(v / v_eps)


HULL_STATE_PORT = Port("hull", RIGID_BODY_STATE, "input", "state of the ship's CG (world frame)")
RESISTANCE_FORCE_PORT = Port("force", WRENCH, "output",
                   "resistance force on the hull: fx only, applied at the CG (moments zero)")
V_EPS_PARAMETER = Parameter("v_eps", DEFAULT_V_EPS, "m/s",
                   "speed scale of the smooth sign tanh(v/v_eps) that makes the force continuous "
                   "through v = 0", low=1e-9)


class ForceElement(Component):
    """Partial base of a force element with direct feedthrough (Modelica: a partial model): its
    outputs are a function of the current inputs and parameters, computed by ``_compute()``
    (True when they are finite; the outputs are then set, else left as they were). This base
    gives ``evaluate``, ``initialize`` (refusing inputs that give no finite output, with the
    message of ``_initial_error``) and ``step`` (refusing a non-finite t or dt <= 0)."""

    @abc.abstractmethod
    def _compute(self) -> bool:
        """Set the outputs from the current inputs; False (outputs untouched) when not finite."""

    def _initial_error(self, t0: float) -> str:
        return f"{type(self).__name__}: the inputs at t0 = {t0} give no finite output"

    def evaluate(self) -> None:
        """Outputs for the current inputs (direct feedthrough); unchanged when not finite."""
        self._compute()

    def initialize(self, t0: float = 0.0) -> None:
        super().initialize(t0)
        if not self._compute():
            raise ValueError(self._initial_error(t0))

    def step(self, t: float, dt: float) -> bool:
        if not (math.isfinite(t) and math.isfinite(dt) and dt > 0.0):
            return False
        ok = self._compute()
        if ok:
            self.time = t + dt
        return ok


class SurgeResistance(ForceElement):
    """Partial base of the surge-resistance force elements: a subclass gives :meth:`resistance`
    R(v) and its parameters; this base reads ``hull.vx``, writes ``resistance`` and the wrench
    ``force`` = (-R, 0, 0, 0, 0, 0) at the CG, with direct feedthrough (``evaluate``), and refuses
    a non-finite result (the output is then left unchanged and ``step`` returns False)."""

    feedthrough_inputs = ("hull.vx",)

    @abc.abstractmethod
    def resistance(self, v: float) -> float:
        """Resistance R (N) at surge speed v (m/s), positive when it opposes forward motion."""

    def _compute(self) -> bool:
        vx = self.values["hull.vx"]
        if not math.isfinite(vx):
            return False
        try:
            R = self.resistance(vx)
        except ValueError:  # a speed outside the model's range, e.g. Re = inf at 1e308 m/s
            return False
        if not math.isfinite(R):
            return False
        self.values["resistance"] = R
        self.values["force.fx"] = -R  # resistance opposes motion; see module docstring
        for name in ("fy", "fz", "mx", "my", "mz"):
            self.values[f"force.{name}"] = 0.0
        return True

    def _initial_error(self, t0: float) -> str:
        return (f"{type(self).__name__}: input hull.vx = {self.values['hull.vx']!r} "
                f"at t0 = {t0} gives no finite resistance")


RESISTANCE_PORT = Port("resistance", Variable("resistance", "N",
                                               "resistance, positive when opposing forward motion"),
                       "output")
