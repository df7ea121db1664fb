"""Propeller open-water characteristics and the propeller force element.

Coefficients: the Wageningen B-series polynomials (Oosterveld & van Oossanen 1975, Re = 2e6),
packaged in ``models/data/wageningen_b_series.txt`` (a verbatim copy of the project's reference
table), or a user CSV of ``J, KT, KQ``.

Definitions (SPEC §2): advance speed ``v_a = v (1 − w)``, advance ratio ``J = v_a / (n D)`` with
the rate ``n ≥ 0`` [rev/s] (reverse rotation is not modelled), thrust ``T = KT ρ n² D⁴``, torque
``Q = KQ ρ n² D⁵``, net thrust on the hull ``T (1 − t)``.

Outside the range where the curves are valid the coefficients are extended *linearly* in J from
the end of the range, with the end slope:

* B-series: the polynomial is used on ``0 ≤ J ≤ J_max`` where ``J_max`` is the advance ratio at
  which KT = 0 (the end of the open-water chart; 2.0 if KT does not vanish before).  ``J < 0``
  (ship moving astern with the propeller turning ahead) uses the tangent at J = 0; J > J_max
  (windmilling) the tangent at J_max.
* user CSV: monotone cubic (PCHIP) interpolation inside the table, the PCHIP end tangents outside.

Because the extension is linear in J, ``n² K(J) = n² K0 + n K1 v_a / D`` stays bounded as
``n → 0`` at any ``v_a``: thrust and torque go continuously to zero, and at ``n = 0`` they are
zero (a stopped propeller's drag is not modelled).  Bollard pull (``v_a = 0``) is J = 0.
"""
from __future__ import annotations

import math
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from models import table9
from models.curves import read_numeric_csv
from models.component import RIGID_BODY_STATE, WRENCH, Parameter, Port, Variable
from models.interfaces import ForceElement

B_SERIES_RESOURCE = "wageningen_b_series.txt"


def b_series_table_text() -> str:
    """The packaged B-series coefficient file (verbatim copy of the reference)."""
    return resources.files("models").joinpath("data", B_SERIES_RESOURCE).read_text()


@lru_cache(maxsize=1)
def b_series_coefficients() -> tuple[np.ndarray, np.ndarray]:
    """(KT terms, KQ terms) as (m, 5) arrays of rows ``C s t u v``:
    K = Σ C J^s (P/D)^t (Ae/A0)^u Z^v."""
    blocks: dict[str, list[list[float]]] = {"KT": [], "KQ": []}
    current = None
    for line in b_series_table_text().splitlines():
        stripped = line.strip()
        if stripped.startswith("# KT terms"):
            current = "KT"
        elif stripped.startswith("# KQ terms"):
            current = "KQ"
        elif stripped.startswith("#") or not stripped:
            if stripped.startswith("# check"):
                current = None
        elif current is not None:
            blocks[current].append([float(x) for x in stripped.split()])
    kt, kq = np.asarray(blocks["KT"]), np.asarray(blocks["KQ"])
    if kt.shape != (39, 5) or kq.shape != (47, 5):
        raise RuntimeError(f"B-series table: expected 39 KT and 47 KQ terms, got {kt.shape}, {kq.shape}")
    return kt, kq


def _check_geometry(pitch_ratio, area_ratio, blades):
    if not (math.isfinite(pitch_ratio) and 0.5 <= pitch_ratio <= 1.4):
        raise ValueError(f"pitch_ratio = {pitch_ratio!r} must lie in [0.5, 1.4] (B-series range)")
    if not (math.isfinite(area_ratio) and 0.30 <= area_ratio <= 1.05):
        raise ValueError(f"area_ratio = {area_ratio!r} must lie in [0.30, 1.05] (B-series range)")
    if int(blades) != blades or not (2 <= blades <= 7):
        raise ValueError(f"blades = {blades!r} must be an integer in [2, 7] (B-series range)")


def _poly_and_slope(terms: np.ndarray, J: float, pitch_ratio, area_ratio, blades):
    C, s, t, u, v = terms.T
    rest = C * pitch_ratio**t * area_ratio**u * float(blades) ** v
    value = float(np.sum(rest * J**s))
    slope = float(np.sum(rest * s * np.where(s > 0, J ** np.maximum(s - 1, 0), 0.0)))
    return value, slope


def b_series_polynomial(J, pitch_ratio, area_ratio, blades):
    """The raw B-series polynomials (KT, KQ) at J (no extension); see :func:`b_series`."""
    kt, kq = b_series_coefficients()
    return (_poly_and_slope(kt, J, pitch_ratio, area_ratio, blades)[0],
            _poly_and_slope(kq, J, pitch_ratio, area_ratio, blades)[0])


@lru_cache(maxsize=64)
def b_series_j_max(pitch_ratio, area_ratio, blades) -> float:
    """Advance ratio where the B-series KT polynomial crosses zero (2.0 if it does not before)."""
    _check_geometry(pitch_ratio, area_ratio, blades)
    kt, _ = b_series_coefficients()

    def f(J):
        return _poly_and_slope(kt, J, pitch_ratio, area_ratio, blades)[0]

    grid = np.linspace(0.0, 2.0, 401)
    values = np.array([f(J) for J in grid])
    sign_change = np.nonzero((values[:-1] > 0) & (values[1:] <= 0))[0]
    if sign_change.size == 0:
        return 2.0
    i = int(sign_change[0])
    from scipy.optimize import brentq  # lazy: importing scipy at FMU start-up crashes C hosts

    return float(brentq(f, grid[i], grid[i + 1], xtol=1e-14))


class OpenWaterCurve:
    """KT(J), KQ(J) with a linear extension outside ``[j_low, j_high]`` (see module docstring).

    ``coefficients(J)`` → (KT, KQ); ``expanded(v_a, n, D)`` → (n² KT, n² KQ) evaluated without
    forming J when J is outside the range, so it is finite and continuous as n → 0.
    """

    def __init__(self, evaluate, j_low: float, j_high: float):
        self._evaluate = evaluate  # J -> (kt, dkt, kq, dkq) inside [j_low, j_high]
        self.j_low, self.j_high = float(j_low), float(j_high)
        self._low = evaluate(self.j_low)
        self._high = evaluate(self.j_high)

    def coefficients(self, J: float) -> tuple[float, float]:
        if J < self.j_low:
            kt, dkt, kq, dkq = self._low
            return kt + dkt * (J - self.j_low), kq + dkq * (J - self.j_low)
        if J > self.j_high:
            kt, dkt, kq, dkq = self._high
            return kt + dkt * (J - self.j_high), kq + dkq * (J - self.j_high)
        kt, _, kq, _ = self._evaluate(J)
        return kt, kq

    def expanded(self, v_a: float, n: float, D: float) -> tuple[float, float]:
        if n < 0.0 or not math.isfinite(n):
            raise ValueError(f"n = {n!r} [rev/s] must be finite and >= 0 (reverse rotation is not modelled)")
        if n == 0.0:
            return 0.0, 0.0
        nd = n * D
        # Inside the range J is bounded, so forming it is safe.
        if self.j_low * nd <= v_a <= self.j_high * nd:
            kt, kq = self.coefficients(v_a / nd)
            return n * n * kt, n * n * kq
        j_end = self.j_low if v_a < self.j_low * nd else self.j_high
        kt, dkt, kq, dkq = self._low if j_end == self.j_low else self._high
        # n² (K + K' (J − J_end)) = n² (K − K' J_end) + K' n v_a / D
        return (n * n * (kt - dkt * j_end) + dkt * n * v_a / D,
                n * n * (kq - dkq * j_end) + dkq * n * v_a / D)


@lru_cache(maxsize=64)
def b_series_curve(pitch_ratio, area_ratio, blades) -> OpenWaterCurve:
    """The B-series :class:`OpenWaterCurve` for one propeller geometry."""
    _check_geometry(pitch_ratio, area_ratio, blades)
    kt_terms, kq_terms = b_series_coefficients()

    def evaluate(J):
        kt, dkt = _poly_and_slope(kt_terms, J, pitch_ratio, area_ratio, blades)
        kq, dkq = _poly_and_slope(kq_terms, J, pitch_ratio, area_ratio, blades)
        return kt, dkt, kq, dkq

    return OpenWaterCurve(evaluate, 0.0, b_series_j_max(pitch_ratio, area_ratio, blades))


def b_series(J, pitch_ratio, area_ratio, blades) -> tuple[float, float]:
    """Wageningen B-series (KT, KQ) at advance ratio J [-] for pitch ratio P/D, expanded area
    ratio Ae/A0 and blade count Z; linear extension outside 0 ≤ J ≤ J_max (module docstring)."""
    J = float(J)
    if not math.isfinite(J):
        raise ValueError(f"J = {J!r} must be finite")
    return b_series_curve(float(pitch_ratio), float(area_ratio), int(blades)).coefficients(J)


def load_open_water_csv(path: str | Path) -> OpenWaterCurve:
    """User open-water curve: CSV rows ``J, KT, KQ`` (header row allowed), J strictly increasing,
    at least two rows; PCHIP inside, linear end tangents outside."""
    from scipy.interpolate import PchipInterpolator  # lazy, see b_series_j_max

    data = read_numeric_csv(path, ("J", "KT", "KQ"))
    J = data[:, 0]
    kt = PchipInterpolator(J, data[:, 1], extrapolate=True)
    kq = PchipInterpolator(J, data[:, 2], extrapolate=True)
    dkt, dkq = kt.derivative(), kq.derivative()

    def evaluate(j):
        return float(kt(j)), float(dkt(j)), float(kq(j)), float(dkq(j))

    return OpenWaterCurve(evaluate, J[0], J[-1])


def propeller_thrust_torque(curve: OpenWaterCurve, v: float, n: float, D: float, rho: float,
                            w: float) -> tuple[float, float]:
    """Open-water thrust T [N] and torque Q [N·m] at ship speed v [m/s] (v_a = v(1−w)),
    rate n ≥ 0 [rev/s], diameter D [m], water density rho [kg/m³]."""
    n2kt, n2kq = curve.expanded(v * (1.0 - w), n, D)
    return n2kt * rho * D**4, n2kq * rho * D**5


def self_propulsion_rate(v, resistance, D, w, t, *, pitch_ratio=1.0, area_ratio=0.55, blades=4,
                         rho=1000.0, curve: OpenWaterCurve | None = None, n_max=200.0) -> float:
    """Rate n [rev/s] at which the net thrust T(1−t) equals ``resistance`` at speed v.

    ``resistance`` is a number [N] or a callable R(v). Solved with scipy.optimize.brentq on
    [0, n_max]; raises ValueError when no rate in that bracket balances R.
    """
    R = float(resistance(v) if callable(resistance) else resistance)
    if not (math.isfinite(R) and R >= 0.0):
        raise ValueError(f"resistance = {R!r} [N] must be finite and >= 0")
    from scipy.optimize import brentq  # lazy, see b_series_j_max

    if curve is None:
        curve = b_series_curve(float(pitch_ratio), float(area_ratio), int(blades))

    def net_excess(n):
        return propeller_thrust_torque(curve, v, n, D, rho, w)[0] * (1.0 - t) - R

    if R == 0.0:
        return 0.0  # thrust vanishes at n = 0
    if net_excess(n_max) <= 0.0:
        raise ValueError(f"no rate n in [0, {n_max}] rev/s gives net thrust {R} N at v = {v} m/s")
    return float(brentq(net_excess, 0.0, n_max, xtol=1e-12, rtol=1e-14))


class Propeller(ForceElement):
    """Propeller force element: open-water KT/KQ with wake fraction and thrust deduction.

    Inputs: ``hull`` (RIGID_BODY_STATE; the surge velocity ``vx`` and ``pitch`` are used) and the
    rate ``n`` [rev/s, ≥ 0].  Outputs: ``force`` (WRENCH) = net thrust T(1−t) along the hull's
    x-axis (fx = T(1−t) cos θ, fz = −T(1−t) sin θ for pitch θ, bow-down positive) applied at
    ``thrust_x, thrust_z`` (body frame, from the CG) → moment my about the CG; ``thrust`` T [N]
    (open-water, before deduction) and ``torque`` Q [N·m].  The advance speed uses the world
    surge velocity vx (small pitch).  Curve: B-series unless ``curve_csv`` names a J,KT,KQ CSV.
    ``step`` refuses (returns False) on non-finite inputs or n < 0.
    """

    description = "propeller thrust and torque from KT/KQ(J) (Wageningen B-series or user CSV)"
    resource_parameters = ("curve_csv",)
    feedthrough_inputs = ("hull.vx", "hull.pitch", "n")
    ports = (
        Port("hull", RIGID_BODY_STATE, "input", "state of the ship's CG (world frame)"),
        Port("n", Variable("n", "1/s", "propeller rate, rev/s (>= 0)", low=0.0), "input"),
        Port("force", WRENCH, "output", "net thrust force and its moment about the CG"),
        Port("thrust", Variable("thrust", "N", "open-water thrust T"), "output"),
        Port("torque", Variable("torque", "N.m", "shaft torque Q"), "output"),
    )
    parameters = (
        Parameter("diameter", table9.PROPELLER_DIAMETER, "m", "propeller diameter D", low=1e-6),
        Parameter("pitch_ratio", table9.PROPELLER_PITCH_RATIO, "1", "B-series pitch ratio P/D", low=0.5, high=1.4),
        Parameter("area_ratio", table9.PROPELLER_AREA_RATIO, "1", "B-series expanded area ratio Ae/A0", low=0.3, high=1.05),
        Parameter("blades", table9.PROPELLER_BLADES, "1", "B-series blade number Z", low=2, high=7, type=int),
        Parameter("wake_fraction", table9.WAKE_FRACTION, "1", "Taylor wake fraction w (v_a = v(1-w))", low=-1.0, high=0.99),
        Parameter("thrust_deduction", table9.THRUST_DEDUCTION, "1", "thrust deduction t (net = T(1-t))", low=-1.0, high=0.99),
        Parameter("water_density", table9.WATER_DENSITY, "kg/m3", "water density", low=1.0),
        Parameter("thrust_x", 0.0, "m", "thrust point from the CG along the hull x-axis"),
        Parameter("thrust_z", 0.0, "m", "thrust point from the CG along the hull z-axis"),
        Parameter("curve_csv", "", "", "optional J,KT,KQ CSV replacing the B-series", type=str),
    )

    def __init__(self, **params):
        super().__init__(**params)
        p = self.p
        if p["curve_csv"]:
            self.curve = load_open_water_csv(p["curve_csv"])
        else:
            self.curve = b_series_curve(p["pitch_ratio"], p["area_ratio"], p["blades"])

    def _compute(self) -> bool:
        v, p = self.values, self.p
        vx, pitch, n = v["hull.vx"], v["hull.pitch"], v["n"]
        if not (math.isfinite(vx) and math.isfinite(pitch) and math.isfinite(n)) or n < 0.0:
            return False
        T, Q = propeller_thrust_torque(self.curve, vx, n, p["diameter"], p["water_density"],
                                       p["wake_fraction"])
        net = T * (1.0 - p["thrust_deduction"])
        c, s = math.cos(pitch), math.sin(pitch)
        fx, fz = net * c, -net * s
        # lever arm in world axes (rotation about +y by pitch), moment my = r_z fx - r_x fz
        rx = p["thrust_x"] * c + p["thrust_z"] * s
        rz = -p["thrust_x"] * s + p["thrust_z"] * c
        my = rz * fx - rx * fz
        if not all(math.isfinite(x) for x in (fx, fz, my, T, Q)):
            return False  # e.g. vx = 1e308: refuse rather than output inf
        v["force.fx"], v["force.fy"], v["force.fz"] = fx, 0.0, fz
        v["force.mx"], v["force.my"], v["force.mz"] = 0.0, my, 0.0
        v["thrust"], v["torque"] = T, Q
        return True

    def _initial_error(self, t0: float) -> str:
        return (f"Propeller: inputs at t0 (hull.vx = {self.values['hull.vx']!r}, "
                f"hull.pitch = {self.values['hull.pitch']!r}, n = {self.values['n']!r}) "
                f"must be finite with n >= 0 [rev/s] and give a finite thrust")


def self_propulsion_rate_table9(v: float = table9.INITIAL_VELOCITY[0]) -> float:
    """Propeller rate n [rev/s] at which T(1−t) equals the Table 9 fitted ice resistance at v
    [m/s] (SPEC §2: the Table 9 scene runs at its self-propulsion point at 0.37 m/s), with the
    assumed Table 9 propeller of :mod:`models.table9`."""
    return self_propulsion_rate(v, table9.fitted_ice_resistance(v), table9.PROPELLER_DIAMETER,
                                table9.WAKE_FRACTION, table9.THRUST_DEDUCTION,
                                pitch_ratio=table9.PROPELLER_PITCH_RATIO,
                                area_ratio=table9.PROPELLER_AREA_RATIO,
                                blades=table9.PROPELLER_BLADES, rho=table9.WATER_DENSITY)
