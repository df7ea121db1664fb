"""Level-ice and open-water resistance: SPEC §2 check values, sign, continuity at v = 0."""
import math

import numpy as np
import pytest

from models import FittedIceResistance, LevelIceResistance, OpenWaterResistance
from models.level_ice import LindqvistHull, LindqvistIce
from models.level_ice import lindqvist as _lindqvist

CHECK = dict(L=100.0, B=20.0, T=7.0, phi=math.radians(30.0), alpha=math.radians(30.0), h=0.5,
             v=2.0, sigma_b=500e3, E=5e9, nu=0.3, mu=0.1, rho_w=1025.0, rho_i=900.0)


def lindqvist(L, B, T, phi, alpha, h, v, sigma_b, E, nu, mu, rho_w, rho_i):
    """models.level_ice.lindqvist from SPEC §2's named values."""
    return _lindqvist(LindqvistHull(L, B, T, phi, alpha), LindqvistIce(h, sigma_b, E, nu, rho_i),
                      v, mu, rho_w)


def test_lindqvist_spec_check_values():
    r = lindqvist(**CHECK)
    # SPEC §2 check values: each computed value rounds to the printed one ...
    assert round(math.degrees(r.psi), 2) == 49.11
    assert round(r.R_c / 1e3, 1) == 48.0
    assert round(r.R_b / 1e3, 1) == 25.1
    assert round(r.R_s / 1e3, 1) == 141.4
    assert round(r.R_ice / 1e3, 1) == 391.8
    # ... and lies within 0.1 % of it where the printed digits resolve 0.1 % (R_b = 25.07 kN is
    # printed to 3 digits, whose rounding step alone is 0.2 %).
    assert math.degrees(r.psi) == pytest.approx(49.11, rel=1e-3)
    assert r.R_c == pytest.approx(48.0e3, rel=1e-3)
    assert r.R_b == pytest.approx(25.1e3, abs=50.0)
    assert r.R_s == pytest.approx(141.4e3, rel=1e-3)
    assert r.R_ice == pytest.approx(391.8e3, rel=1e-3)
    # attributes and keys agree; eq. 19 assembles the parts
    assert r["R_ice"] == r.R_ice and set(r.keys()) >= {"psi", "R_c", "R_b", "R_s", "R_ice"}
    g, v, h, L = 9.81, 2.0, 0.5, 100.0
    eq19 = (r.R_c + r.R_b) * (1 + 1.4 * v / math.sqrt(g * h)) + r.R_s * (1 + 9.4 * v / math.sqrt(g * L))
    assert r.R_ice == pytest.approx(eq19, rel=1e-14)
    assert r.fx == -r.R_ice


def test_lindqvist_zero_and_astern_are_finite_and_oppose_motion():
    at_zero = lindqvist(**{**CHECK, "v": 0.0})
    assert at_zero.R_ice == 0.0 and math.isfinite(at_zero.R_ice_magnitude)
    ahead = lindqvist(**{**CHECK, "v": 1.0})
    astern = lindqvist(**{**CHECK, "v": -1.0})
    assert ahead.R_ice > 0 and ahead.fx < 0          # resistance pushes back (−x) going ahead
    assert astern.R_ice == -ahead.R_ice and astern.fx > 0   # and forward going astern
    # continuity through v = 0: |R| bounded by magnitude(0) * |v|/v_eps
    speeds = np.linspace(-0.05, 0.05, 201)
    values = np.array([lindqvist(**{**CHECK, "v": s}).R_ice for s in speeds])
    assert np.all(np.isfinite(values))
    assert np.max(np.abs(np.diff(values))) < 0.06 * at_zero.R_ice_magnitude
    assert np.all(np.diff(values) > 0)  # monotone: no jump, no sign flip


def test_lindqvist_rejects_bad_input():
    with pytest.raises(ValueError, match="h"):
        lindqvist(**{**CHECK, "h": 0.0})
    with pytest.raises(ValueError, match="phi"):
        lindqvist(**{**CHECK, "phi": math.pi / 2})
    with pytest.raises(ValueError, match="mu"):
        lindqvist(**{**CHECK, "mu": 5.0})


def _fx(component, vx):
    component["hull.vx"] = vx
    assert component.step(0.0, 0.01)
    return component["force.fx"]


def test_fitted_table9_curve_opposes_motion():
    ice = FittedIceResistance()
    ice.initialize()
    for v in (0.2, 0.37, 1.0):
        assert _fx(ice, v) == pytest.approx(-(264.32 * v + 140.60), rel=1e-12)
        assert _fx(ice, -v) == pytest.approx(264.32 * v + 140.60, rel=1e-12)
    assert _fx(ice, 0.0) == 0.0
    assert abs(_fx(ice, 1e-4)) == pytest.approx((264.32e-4 + 140.60) * math.tanh(1e-4 / 0.01), rel=1e-12)
    assert all(ice[f"force.{k}"] == 0.0 for k in ("fy", "fz", "mx", "my", "mz"))
    ice["hull.vx"] = math.nan
    assert not ice.step(0.0, 0.01)  # refuses (fmi2Discard) instead of returning NaN


def test_level_ice_component_matches_function():
    comp = LevelIceResistance(length=100.0, beam=20.0, draft=7.0, ice_thickness=0.5,
                              bending_strength=500e3, ice_youngs_modulus=5e9, friction=0.1,
                              water_density=1025.0, ice_density=900.0)
    comp.initialize()
    assert -_fx(comp, 2.0) == pytest.approx(391.8e3, rel=1e-3)
    with pytest.raises(ValueError, match="mu"):
        LevelIceResistance(friction=5.0)


def test_open_water_ittc1957():
    S, L, k, nu, rho = 8.0, 5.754, 0.1, 1.79e-6, 1000.0
    ow = OpenWaterResistance(wetted_surface=S, length=L, form_factor=k, kinematic_viscosity=nu,
                             water_density=rho)
    ow.initialize()
    v = 1.2
    Re = v * L / nu
    expected = 0.5 * rho * S * v * v * (1 + k) * 0.075 / (math.log10(Re) - 2) ** 2
    assert -_fx(ow, v) == pytest.approx(expected, rel=1e-12)
    assert _fx(ow, -v) == pytest.approx(expected, rel=1e-12)
    assert _fx(ow, 0.0) == 0.0 and math.isfinite(_fx(ow, 1e-9))


def test_open_water_user_curve(tmp_path):
    path = tmp_path / "curve.csv"
    path.write_text("v,R\n0.5,10\n1.0,35\n")
    ow = OpenWaterResistance(curve_csv=str(path))
    ow.initialize()
    assert -_fx(ow, 0.75) == pytest.approx(22.5)
    assert -_fx(ow, 0.25) == pytest.approx(5.0 * math.tanh(25.0))  # R(0)=0 prepended
    assert -_fx(ow, 2.0) == pytest.approx(35.0 * 4.0)       # v² beyond the table
    assert _fx(ow, -0.75) == pytest.approx(22.5)
    with pytest.raises(ValueError, match="curve_csv"):
        OpenWaterResistance(curve_csv=str(tmp_path / "missing.csv"))
