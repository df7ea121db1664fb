"""Propeller: B-series check values, user curves, bollard/astern, self-propulsion root."""
import math
import re

import numpy as np
import pytest

from models import Propeller, b_series, self_propulsion_rate
from models.propeller import (b_series_j_max, b_series_polynomial, b_series_table_text,
                              load_open_water_csv, propeller_thrust_torque)
from tests.support.shipped import REPO_ROOT

#: the project's shared reference folder sits next to the repository (../shared); the sha256 of
#: its B-series table, so the check runs on a clone without that folder too
SHARED_REFERENCE = (REPO_ROOT.parent / "shared" / "reference"
                    / "wageningen-b-series.txt")
REFERENCE_SHA256 = "737db6d86edaf3c6d48df2e9ea5307063ec3cf51b064abb03bb698a7c2a3a466"
CHECK_LINE = re.compile(r"#\s*J=([\d.]+)\s+P/D=([\d.]+)\s+Ae/Ao=([\d.]+)\s+Z=(\d+)\s*:\s*"
                        r"KT=([\d.]+)\s+10KQ=([\d.]+)\s+eta0=([\d.]+)")


def check_values():
    rows = [tuple(float(x) for x in m.groups()) for m in CHECK_LINE.finditer(b_series_table_text())]
    assert len(rows) == 6
    return rows


def test_packaged_table_is_the_reference():
    import hashlib
    packaged = b_series_table_text()
    assert hashlib.sha256(packaged.encode()).hexdigest() == REFERENCE_SHA256
    if SHARED_REFERENCE.exists():
        assert packaged == SHARED_REFERENCE.read_text()


@pytest.mark.parametrize("row", check_values())
def test_b_series_check_values(row):
    J, pd, ae, z, kt_ref, kq10_ref, eta_ref = row
    kt, kq = b_series(J, pd, ae, int(z))
    assert kt == pytest.approx(kt_ref, abs=1e-5)
    assert 10 * kq == pytest.approx(kq10_ref, abs=1e-5)
    eta = J * kt / (2 * math.pi * kq)
    assert eta == pytest.approx(eta_ref, abs=1e-4)  # eta0 printed to 4 decimals


def test_b_series_extension_is_linear_and_continuous():
    j_max = b_series_j_max(1.0, 0.55, 4)
    assert b_series_polynomial(j_max, 1.0, 0.55, 4)[0] == pytest.approx(0.0, abs=1e-12)
    eps = 1e-6
    for J0 in (0.0, j_max):
        inside = b_series(J0, 1.0, 0.55, 4)
        outside = b_series(J0 + (eps if J0 else -eps), 1.0, 0.55, 4)
        assert outside[0] == pytest.approx(inside[0], abs=1e-5)
    # J < 0: tangent at 0, so a second difference vanishes
    k = [b_series(J, 1.0, 0.55, 4)[0] for J in (-0.3, -0.2, -0.1)]
    assert k[0] - 2 * k[1] + k[2] == pytest.approx(0.0, abs=1e-12)
    assert k[0] > k[1] > k[2] > b_series(0.0, 1.0, 0.55, 4)[0]  # more thrust when v_a < 0
    with pytest.raises(ValueError, match="pitch_ratio"):
        b_series(0.5, 2.0, 0.55, 4)


def test_user_csv_interpolation_and_extrapolation(tmp_path):
    grid = np.linspace(0.0, 1.0, 11)
    kt = np.array([b_series_polynomial(J, 1.0, 0.55, 4)[0] for J in grid])
    kq = np.array([b_series_polynomial(J, 1.0, 0.55, 4)[1] for J in grid])
    path = tmp_path / "prop.csv"
    path.write_text("J,KT,KQ\n" + "".join(f"{a},{b},{c}\n" for a, b, c in zip(grid, kt, kq)))
    curve = load_open_water_csv(path)
    # table points exactly; between them PCHIP stays close to the smooth polynomial
    for J, a, b in zip(grid, kt, kq):
        assert curve.coefficients(J) == pytest.approx((a, b), abs=1e-14)
    fine = np.linspace(0.0, 1.0, 101)
    err = max(abs(curve.coefficients(J)[0] - b_series_polynomial(J, 1.0, 0.55, 4)[0]) for J in fine)
    assert err < 2e-3
    # beyond the ends: straight lines (zero second difference), continuous at the ends
    for Js in ((1.2, 1.4, 1.6), (-0.1, -0.2, -0.3)):
        vals = [curve.coefficients(J)[0] for J in Js]
        assert vals[0] - 2 * vals[1] + vals[2] == pytest.approx(0.0, abs=1e-12)
    assert curve.coefficients(1.0 + 1e-9)[0] == pytest.approx(kt[-1], abs=1e-8)
    comp = Propeller(curve_csv=str(path))
    comp.set_inputs(hull__vx=0.5, n=10.0)
    comp.initialize()
    J = 0.5 * 0.8 / (10.0 * 0.25)
    assert comp["thrust"] == pytest.approx(curve.coefficients(J)[0] * 1000 * 100 * 0.25**4, rel=1e-12)
    bad = tmp_path / "bad.csv"
    bad.write_text("J,KT,KQ\n0.5,0.2,0.03\n0.4,0.25,0.035\n")
    with pytest.raises(ValueError, match="increasing"):
        load_open_water_csv(bad)


def test_thrust_torque_bollard_astern_and_stopped():
    D, rho = 0.25, 1000.0
    prop = Propeller()
    prop.set_inputs(hull__vx=0.0, n=12.0)
    prop.initialize()
    kt0, kq0 = b_series(0.0, 1.0, 0.55, 4)
    assert prop["thrust"] == pytest.approx(kt0 * rho * 144 * D**4, rel=1e-12)   # bollard pull
    assert prop["torque"] == pytest.approx(kq0 * rho * 144 * D**5, rel=1e-12)
    assert prop["force.fx"] == pytest.approx(prop["thrust"] * 0.85, rel=1e-12)
    # astern motion, propeller ahead: J < 0, more thrust than bollard, finite
    prop.set_inputs(hull__vx=-0.5)
    assert prop.step(0.0, 0.1) and prop["thrust"] > kt0 * rho * 144 * D**4
    # n = 0: no thrust; n -> 0 at any speed tends to 0 continuously (no blow-up as J -> inf)
    curve = prop.curve
    assert propeller_thrust_torque(curve, 0.5, 0.0, D, rho, 0.2) == (0.0, 0.0)
    for v in (0.5, -0.5):
        small = [abs(propeller_thrust_torque(curve, v, n, D, rho, 0.2)[0]) for n in (1e-2, 1e-4, 1e-8)]
        assert small[0] > small[1] > small[2] and small[2] < 1e-6
    prop.set_inputs(n=-1.0)
    assert not prop.step(0.0, 0.1)   # reverse rotation is refused, not silently used


def test_pitch_tilts_thrust_and_lever_gives_moment():
    prop = Propeller(thrust_x=-2.8, thrust_z=-0.3)
    prop.set_inputs(hull__vx=0.4, hull__pitch=0.05, n=10.0)
    prop.initialize()
    net = prop["thrust"] * 0.85
    assert prop["force.fx"] == pytest.approx(net * math.cos(0.05), rel=1e-12)
    assert prop["force.fz"] == pytest.approx(-net * math.sin(0.05), rel=1e-12)
    # moment = r x F with r the lever rotated by the pitch (about +y)
    c, s = math.cos(0.05), math.sin(0.05)
    r = np.array([-2.8 * c - 0.3 * s, 0.0, 2.8 * s - 0.3 * c])
    F = np.array([prop["force.fx"], 0.0, prop["force.fz"]])
    assert prop["force.my"] == pytest.approx(np.cross(r, F)[1], rel=1e-12)


def test_self_propulsion_round_trip():
    D, w, t = 0.25, 0.2, 0.15
    for v, R in ((0.37, 264.32 * 0.37 + 140.60), (1.0, 50.0), (-0.3, 80.0)):
        n = self_propulsion_rate(v, R, D, w, t)
        T, _ = propeller_thrust_torque(Propeller().curve, v, n, D, 1000.0, w)
        assert T * (1 - t) == pytest.approx(R, rel=1e-10)
    n = self_propulsion_rate(0.37, lambda v: 264.32 * v + 140.60, D, w, t)
    prop = Propeller()
    prop.set_inputs(hull__vx=0.37, n=n)
    prop.initialize()
    assert prop["force.fx"] == pytest.approx(264.32 * 0.37 + 140.60, rel=1e-10)
    with pytest.raises(ValueError, match="no rate"):
        self_propulsion_rate(0.37, 1e9, D, w, t)
