"""Level-ice resistance of a ship: the Lindqvist (1989) model and the Table 9 fitted curve (the
open-water resistance and the ITTC-1957 line are :mod:`models.open_water`; the partial base and
ports are :mod:`models.interfaces`).

Sign convention (all three force elements and :func:`lindqvist`): a *resistance* ``R`` is
positive when it opposes forward motion (``v > 0``); it is the resistance magnitude at ``|v|``
times a smooth sign of ``v``,

    R(v) = R_mag(|v|) * tanh(v / v_eps),

so ``R(-v) = -R(v)``: going astern, the resistance points forward (+x).  The regularisation
``tanh(v / v_eps)`` makes the force continuous through ``v = 0`` (where it is zero) instead of
jumping by ``2 R_mag(0)``; with the default ``v_eps = 0.01 m/s`` it equals 1 to better than
1e-15 above 0.2 m/s.  The surge force on the hull is ``fx = -R``.  The velocity-dependent
factors use ``|v|``.  The force is taken horizontal (world x) and applied at the CG height, so
the moments are zero: the source study (§2.5.1) gives only the resistance, not its point of
application, so the ice-load lever arm about the CG is not modelled.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from models import table9
from models.component import Parameter
from models.interfaces import (DEFAULT_V_EPS, HULL_STATE_PORT, RESISTANCE_FORCE_PORT,  # noqa: F401
                               RESISTANCE_PORT, V_EPS_PARAMETER, SurgeResistance, smooth_sign)
# moved to models.open_water; importable from here for existing code
from models.open_water import (OpenWaterResistance, ittc1957_friction_coefficient,  # noqa: F401
                               load_resistance_curve)


@dataclass(frozen=True)
class LindqvistResult:
    """Lindqvist resistance components [N] and the angle psi [rad]; also readable as a mapping.

    ``R_c``, ``R_b``, ``R_s`` are the (velocity-independent, non-negative) crushing, bending and
    submersion terms; ``R_ice`` is eq. 19 at ``|v|`` times ``tanh(v / v_eps)`` (positive when it
    opposes forward motion); ``R_ice_magnitude`` is eq. 19 at ``|v|``; ``fx`` = ``-R_ice`` is the
    surge force on the hull.
    """

    psi: float
    R_c: float
    R_b: float
    R_s: float
    R_ice: float
    R_ice_magnitude: float
    fx: float

    def __getitem__(self, key: str) -> float:
        if key not in self.__dataclass_fields__:
            raise KeyError(key)
        return getattr(self, key)

    def keys(self):
        return self.__dataclass_fields__.keys()

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _require(name: str, value: float, low: float, high: float, unit: str,
             low_open: bool = False, high_open: bool = False) -> float:
    value = float(value)
    ok = math.isfinite(value) and (value > low if low_open else value >= low) and (
        value < high if high_open else value <= high)
    if not ok:
        lo = "(" if low_open else "["
        hi = ")" if high_open else "]"
        raise ValueError(f"{name} = {value!r} [{unit}] must lie in {lo}{low}, {high}{hi}")
    return value


@dataclass(frozen=True)
class LindqvistHull:
    """The hull of :func:`lindqvist` (SI): ``L`` waterline length [m], ``B`` beam [m], ``T``
    draft [m], ``phi`` stem angle [rad], ``alpha`` waterline entrance angle [rad]."""

    L: float
    B: float
    T: float
    phi: float
    alpha: float


@dataclass(frozen=True)
class LindqvistIce:
    """The level ice of :func:`lindqvist` (SI): ``h`` thickness [m], ``sigma_b`` bending
    strength [Pa], ``E`` Young's modulus [Pa], ``nu`` Poisson ratio [-], ``rho_i`` density
    [kg/m³]."""

    h: float
    sigma_b: float
    E: float
    nu: float
    rho_i: float


def lindqvist(hull: LindqvistHull, ice: LindqvistIce, v, mu, rho_w, g=9.81,
              v_eps=DEFAULT_V_EPS) -> LindqvistResult:
    """Lindqvist (1989) level-ice resistance, source study eq. 19 with SPEC §2's R_c, R_b, R_s.

    Parameters (SI): ``hull`` (:class:`LindqvistHull`: L, B, T, phi, alpha), ``ice``
    (:class:`LindqvistIce`: h, sigma_b, E, nu, rho_i), ``v`` ship speed [m/s] (any sign), ``mu``
    ice–hull friction coefficient [-], ``rho_w`` water density [kg/m³], ``g`` [m/s²], ``v_eps``
    sign-regularisation speed [m/s]. Each value is checked in the order L, B, T, phi, alpha, h,
    v, sigma_b, E, nu, mu, rho_w, rho_i, g, v_eps; the first out of range raises ValueError
    naming it.

        psi = atan(tan phi / sin alpha)
        R_c = ½ σ_b h² (tan φ + μ cos φ / cos ψ) / (1 − μ sin φ / cos ψ)
        R_b = 27/64 σ_b B h^1.5 / sqrt(E / (12 (1−ν²) ρ_w g)) (tan ψ + μ cos φ/(sin α cos ψ)) (1 + 1/cos ψ)
        R_s = (ρ_w − ρ_i) g h B [T(B+T)/(B+2T) + μ(0.7 L − T/tan φ − B/(4 tan α)
              + T cos φ cos ψ sqrt(1/sin²φ + 1/tan²α))]
        R_ice = [(R_c + R_b)(1 + 1.4 |v|/sqrt(g h)) + R_s (1 + 9.4 |v|/sqrt(g L))] tanh(v/v_eps)
    """
    L = _require("L", hull.L, 0.0, math.inf, "m", low_open=True)
    B = _require("B", hull.B, 0.0, math.inf, "m", low_open=True)
    T = _require("T", hull.T, 0.0, math.inf, "m", low_open=True)
    phi = _require("phi", hull.phi, 0.0, math.pi / 2, "rad", low_open=True, high_open=True)
    alpha = _require("alpha", hull.alpha, 0.0, math.pi / 2, "rad", low_open=True)
    h = _require("h", ice.h, 0.0, math.inf, "m", low_open=True)
    v = _require("v", v, -math.inf, math.inf, "m/s")
    sigma_b = _require("sigma_b", ice.sigma_b, 0.0, math.inf, "Pa")
    E = _require("E", ice.E, 0.0, math.inf, "Pa", low_open=True)
    nu = _require("nu", ice.nu, 0.0, 0.5, "-", high_open=True)
    mu = _require("mu", mu, 0.0, math.inf, "-")
    rho_w = _require("rho_w", rho_w, 0.0, math.inf, "kg/m3", low_open=True)
    rho_i = _require("rho_i", ice.rho_i, 0.0, rho_w, "kg/m3 (at most rho_w)")
    g = _require("g", g, 0.0, math.inf, "m/s2", low_open=True)
    v_eps = _require("v_eps", v_eps, 0.0, math.inf, "m/s", low_open=True)

    psi = math.atan(math.tan(phi) / math.sin(alpha))
    cos_psi = math.cos(psi)
    crushing_denominator = 1.0 - mu * math.sin(phi) / cos_psi
    if crushing_denominator <= 0.0:
        raise ValueError(
            f"mu = {mu} is too large for phi = {phi} rad, alpha = {alpha} rad: the crushing term "
            f"needs mu < cos(psi)/sin(phi) = {cos_psi / math.sin(phi):.6g}")
    R_c = 0.5 * sigma_b * h**2 * (math.tan(phi) + mu * math.cos(phi) / cos_psi) / crushing_denominator
    flexural = math.sqrt(E / (12.0 * (1.0 - nu**2) * rho_w * g))
    R_b = (27.0 / 64.0) * sigma_b * B * h**1.5 / flexural * (
        math.tan(psi) + mu * math.cos(phi) / (math.sin(alpha) * cos_psi)) * (1.0 + 1.0 / cos_psi)
    R_s = (rho_w - rho_i) * g * h * B * (
        T * (B + T) / (B + 2.0 * T)
        + mu * (0.7 * L - T / math.tan(phi) - B / (4.0 * math.tan(alpha))
                + T * math.cos(phi) * cos_psi
                * math.sqrt(1.0 / math.sin(phi)**2 + 1.0 / math.tan(alpha)**2)))
    speed = abs(v)
    magnitude = (R_c + R_b) * (1.0 + 1.4 * speed / math.sqrt(g * h)) + R_s * (
        1.0 + 9.4 * speed / math.sqrt(g * L))
    R_ice = magnitude * smooth_sign(v, v_eps)
    return LindqvistResult(psi=psi, R_c=R_c, R_b=R_b, R_s=R_s, R_ice=R_ice,
                           R_ice_magnitude=magnitude, fx=-R_ice)


# -- components ----------------------------------------------------------------------------

class LevelIceResistance(SurgeResistance):
    """Lindqvist (1989) level-ice resistance (eq. 19) as a force element.

    ``force.fx = -R_ice(hull.vx)``; see :func:`lindqvist` and the module docstring for the sign
    convention and regularisation. Defaults (models.table9): the Table 9 hull (L_wl, beam, draft
    from KG and the initial CG, hull friction 0.2) and the Table 10 ice (density, bending
    strength, Poisson ratio, thickness = rubble thickness) with a model-ice E of 50 MPa.
    """

    description = "Lindqvist (1989) level-ice resistance, source eq. 19"
    ports = (HULL_STATE_PORT, RESISTANCE_FORCE_PORT, RESISTANCE_PORT)
    parameters = (
        Parameter("length", table9.WATERLINE_LENGTH, "m", "waterline length L", low=1e-6),
        Parameter("beam", table9.BEAM, "m", "waterline beam B", low=1e-6),
        Parameter("draft", table9.DRAFT_ESTIMATE, "m", "draft T", low=1e-6),
        Parameter("stem_angle", math.radians(table9.STEM_ANGLE_DEG), "rad", "stem angle phi",
                  low=1e-6, high=math.pi / 2 - 1e-6),
        Parameter("entrance_angle", math.radians(table9.ENTRANCE_ANGLE_DEG), "rad",
                  "waterline entrance angle alpha", low=1e-6, high=math.pi / 2),
        Parameter("ice_thickness", table9.LEVEL_ICE_THICKNESS, "m", "level-ice thickness h", low=1e-6),
        Parameter("bending_strength", table9.ICE_BENDING_STRENGTH, "Pa", "ice flexural strength sigma_b",
                  low=0.0),
        Parameter("ice_youngs_modulus", table9.LEVEL_ICE_YOUNGS_MODULUS, "Pa", "ice Young's modulus E",
                  low=1.0),
        Parameter("ice_poisson_ratio", table9.ICE_POISSON_RATIO, "1", "ice Poisson ratio nu", low=0.0,
                  high=0.4999),
        Parameter("friction", table9.HULL_FRICTION, "1", "ice-hull friction coefficient mu", low=0.0),
        Parameter("water_density", table9.WATER_DENSITY, "kg/m3", "water density rho_w", low=1.0),
        Parameter("ice_density", table9.ICE_DENSITY, "kg/m3", "ice density rho_i", low=1.0),
        Parameter("g", table9.G, "m/s2", "gravitational acceleration", low=1e-6),
        V_EPS_PARAMETER,
    )

    def __init__(self, **params):
        super().__init__(**params)
        # Validate the whole parameter set once (e.g. mu too large for the angles).
        self.resistance(0.0)

    def resistance(self, v: float) -> float:
        p = self.p
        hull = LindqvistHull(p["length"], p["beam"], p["draft"], p["stem_angle"],
                             p["entrance_angle"])
        ice = LindqvistIce(p["ice_thickness"], p["bending_strength"], p["ice_youngs_modulus"],
                           p["ice_poisson_ratio"], p["ice_density"])
        return lindqvist(hull, ice, v, p["friction"], p["water_density"], p["g"],
                         p["v_eps"]).R_ice


class FittedIceResistance(SurgeResistance):
    """Linear fitted ice resistance R = slope·|v| + intercept (Table 9: 264.32·v + 140.60 N),
    times tanh(v/v_eps) so it opposes motion and is continuous at v = 0.  The Table 9 curve
    includes open-water resistance (SPEC §2)."""

    description = "fitted level-ice resistance curve R = a|v| + b opposing motion (Table 9)"
    ports = (HULL_STATE_PORT, RESISTANCE_FORCE_PORT, RESISTANCE_PORT)
    parameters = (
        Parameter("slope", table9.ICE_RESISTANCE_SLOPE, "N.s/m", "a in R = a|v| + b (Table 9)",
                  low=0.0),
        Parameter("intercept", table9.ICE_RESISTANCE_INTERCEPT, "N", "b in R = a|v| + b (Table 9)",
                  low=0.0),
        V_EPS_PARAMETER,
    )

    def resistance(self, v: float) -> float:
        return (self.p["slope"] * abs(v) + self.p["intercept"]) * smooth_sign(v, self.p["v_eps"])
