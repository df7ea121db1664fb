"""Open-water (calm-water) resistance of a ship: the ITTC-1957 friction line with a form factor,
or a user v,R curve. Sign convention and regularisation: :mod:`models.interfaces`."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from models import table9
from models.component import Parameter
from models.curves import read_numeric_csv
from models.interfaces import (HULL_STATE_PORT, RESISTANCE_FORCE_PORT, RESISTANCE_PORT,
                               V_EPS_PARAMETER, SurgeResistance, smooth_sign)

__all__ = ["OpenWaterResistance", "ittc1957_friction_coefficient", "load_resistance_curve"]


def ittc1957_friction_coefficient(reynolds: float) -> float:
    """ITTC-1957 model-ship correlation line C_F = 0.075 / (log10 Re − 2)² [-] (Re > 100)."""
    if not (math.isfinite(reynolds) and reynolds > 100.0):
        raise ValueError(f"reynolds = {reynolds!r} must be a finite number > 100")
    return 0.075 / (math.log10(reynolds) - 2.0) ** 2


def load_resistance_curve(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a CSV of ``v,R`` rows (speed ≥ 0 strictly increasing [m/s], resistance ≥ 0 [N]);
    a first row that is not numeric is taken as a header."""
    data = read_numeric_csv(path, ("v", "R"))
    v, R = data[:, 0], data[:, 1]
    if not (v[0] >= 0.0 and np.all(R >= 0)):
        raise ValueError(f"curve_csv {path}: v must be >= 0 and strictly increasing [m/s], R >= 0 [N]")
    return v, R


class OpenWaterResistance(SurgeResistance):
    """Open-water (calm-water) resistance.

    Default: ITTC-1957 friction line with a form factor,
    ``R = ½ ρ S (1+k) C_F(Re) v|v|``, ``C_F = 0.075/(log10 Re − 2)²``, ``Re = |v| L / ν``.
    The line is singular at Re = 100 and meaningless in laminar flow, so C_F is evaluated at
    ``max(Re, reynolds_min)``; because R ∝ v|v| the force is continuous and smooth at v = 0
    without further regularisation.  ``wetted_surface`` S comes from the hull mesh at the
    floating draft (models.hull); the default is the Table 9 estimate (models.table9).

    With ``curve_csv`` set, R(|v|) is read from a ``v,R`` table instead: linear interpolation,
    R(0) = 0 assumed when the table starts above 0, beyond the last point R ∝ v² through the
    last point; the sign follows tanh(v/v_eps).
    """

    description = "ITTC-1957 open-water resistance with form factor, or a user v,R curve"
    resource_parameters = ("curve_csv",)
    ports = (HULL_STATE_PORT, RESISTANCE_FORCE_PORT, RESISTANCE_PORT)
    parameters = (
        Parameter("wetted_surface", table9.WETTED_SURFACE, "m2",
                  "wetted surface S at the floating draft", low=0.0),
        Parameter("length", table9.WATERLINE_LENGTH, "m", "waterline length for the Reynolds number", low=1e-6),
        Parameter("form_factor", table9.FORM_FACTOR, "1", "form factor k in (1+k) C_F", low=0.0),
        Parameter("water_density", table9.WATER_DENSITY, "kg/m3", "water density rho", low=1.0),
        Parameter("kinematic_viscosity", 1.79e-6, "m2/s",
                  "water kinematic viscosity (1.79e-6: fresh water at 0 °C, ice basin)", low=1e-9),
        Parameter("reynolds_min", 1e5, "1", "C_F is evaluated at max(Re, reynolds_min)",
                  low=1e3),
        Parameter("curve_csv", "", "", "optional v,R CSV replacing the ITTC line", type=str),
        V_EPS_PARAMETER,
    )

    def __init__(self, **params):
        super().__init__(**params)
        self._curve = None
        if self.p["curve_csv"]:
            v, R = load_resistance_curve(self.p["curve_csv"])
            if v[0] > 0.0:
                v, R = np.concatenate(([0.0], v)), np.concatenate(([0.0], R))
            self._curve = (v, R)

    def resistance(self, v: float) -> float:
        p = self.p
        speed = abs(v)
        if self._curve is not None:
            vs, Rs = self._curve
            if speed <= vs[-1]:
                magnitude = float(np.interp(speed, vs, Rs))
            else:
                magnitude = float(Rs[-1] * (speed / vs[-1]) ** 2)
            return magnitude * smooth_sign(v, p["v_eps"])
        reynolds = max(speed * p["length"] / p["kinematic_viscosity"], p["reynolds_min"])
        c_f = ittc1957_friction_coefficient(reynolds)
        return 0.5 * p["water_density"] * p["wetted_surface"] * (1.0 + p["form_factor"]) * c_f * v * speed
