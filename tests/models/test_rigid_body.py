"""Ship rigid body: exact kinematics under constant force, oscillator period/energy, order 2."""
import math

import numpy as np
import pytest

from models import ShipRigidBody, System
from models.spring_damper import LinearSpringDamper


def test_constant_force_gives_exact_kinematics():
    m, a11, I_extra = 1433.13, 70.0, 50.0
    body = ShipRigidBody(mass=m, added_mass_surge=a11, added_inertia_pitch=I_extra, x0=-3.0,
                         z0=-0.12, vx0=0.37, vz0=0.1, wy0=-0.02, pitch0=0.01)
    Fx, Fz, My = 250.0, 3000.0, 40.0
    body.set_port("propeller", {"fx": Fx, "fz": Fz, "my": My})
    body.initialize(0.0)
    ax, az = Fx / (m + a11), (Fz - m * 9.81) / m
    alpha = My / (m * (0.25 * 5.754) ** 2 + I_extra)
    t = 0.0
    for dt in (0.013, 0.1, 0.0007, 0.25, 0.05):   # uneven steps, forces held
        assert body.step(t, dt)
        t += dt
    s = body.get_port("state")
    assert s["x"] == pytest.approx(-3.0 + 0.37 * t + 0.5 * ax * t * t, rel=1e-13)
    assert s["vx"] == pytest.approx(0.37 + ax * t, rel=1e-13)
    assert s["z"] == pytest.approx(-0.12 + 0.1 * t + 0.5 * az * t * t, rel=1e-13)
    assert s["vz"] == pytest.approx(0.1 + az * t, rel=1e-13)
    assert s["pitch"] == pytest.approx(0.01 - 0.02 * t + 0.5 * alpha * t * t, rel=1e-13)
    assert s["wy"] == pytest.approx(-0.02 + alpha * t, rel=1e-13)
    assert (s["ax"], s["az"], s["alpha_y"]) == pytest.approx((ax, az, alpha), rel=1e-13)
    assert (s["y"], s["roll"], s["yaw"], s["vy"]) == (1.569, 0.0, 0.0, 0.0)


def test_ports_are_summed_and_held_dofs_stay():
    body = ShipRigidBody(free_heave=False, free_pitch=False, vz0=1.0, wy0=1.0, added_mass_surge=0.0)
    for port in ("ridge", "hydrostatics", "level_ice", "propeller", "open_water", "external"):
        body[f"{port}.fx"] = 10.0
        body[f"{port}.fz"] = 1e4
        body[f"{port}.my"] = 1e3
    body.initialize()
    assert body.step(0.0, 0.5)
    s = body.get_port("state")
    assert s["ax"] == pytest.approx(60.0 / 1433.13, rel=1e-14)
    assert (s["z"], s["vz"], s["pitch"], s["wy"]) == (-0.12, 0.0, 0.0, 0.0)
    body["ridge.fx"] = math.nan
    assert not body.step(0.5, 0.5)
    with pytest.raises(ValueError, match="mass"):
        ShipRigidBody(mass=-1.0)


def _heave_oscillator(h, periods=10.0, extrapolate=True, damping=0.0):
    """Ship on a linear heave spring (k) about anchor 0: z(t) = z_eq + A cos(ωt)."""
    m, k = 1433.13, 44000.0
    system = System(h)
    system.add("ship", ShipRigidBody(mass=m, x0=0.0, z0=0.0, vx0=0.0, free_pitch=False,
                                     heave_damping=damping, force_extrapolation=extrapolate))
    system.add("spring", LinearSpringDamper(stiffness_z=k))
    system.connect("ship.state", "spring.body")
    system.connect("spring.wrench", "ship.external")
    system.record(["ship.state.z", "ship.state.vz"])
    omega = math.sqrt(k / m)
    res = system.run(periods * 2 * math.pi / omega)
    return res, m, k, omega


def _period_and_energy(res, m, k):
    z_eq = -m * 9.81 / k
    t, u, vz = res["time"], res["ship.state.z"] - z_eq, res["ship.state.vz"]
    idx = np.nonzero((u[:-1] < 0) & (u[1:] >= 0))[0]   # upward zero crossings, interpolated
    crossings = t[idx] - u[idx] * (t[idx + 1] - t[idx]) / (u[idx + 1] - u[idx])
    energy = 0.5 * m * vz**2 + 0.5 * k * u**2
    return np.mean(np.diff(crossings)), energy / energy[0] - 1.0


def test_free_heave_oscillation_period_energy_and_second_order():
    res, m, k, omega = _heave_oscillator(0.01)     # ωh = 0.055
    res2, *_ = _heave_oscillator(0.005)
    exact_period = 2 * math.pi / omega
    period, energy_error = _period_and_energy(res, m, k)
    period2, energy_error2 = _period_and_energy(res2, m, k)
    assert period == pytest.approx(exact_period, rel=1e-3)
    assert (period - exact_period) / (period2 - exact_period) == pytest.approx(4.0, rel=0.05)
    assert np.max(np.abs(energy_error)) < 1e-2       # over 10 periods
    assert energy_error[-1] / energy_error2[-1] > 6.0  # drift per unit time ~ h^3
    z_eq = -m * 9.81 / k
    err = np.max(np.abs(res["ship.state.z"] - z_eq * (1 - np.cos(omega * res["time"]))))
    err2 = np.max(np.abs(res2["ship.state.z"] - z_eq * (1 - np.cos(omega * res2["time"]))))
    assert err / err2 == pytest.approx(4.0, rel=0.1)   # second-order trajectory error
    # zero-order hold (force_extrapolation = false) is first order and gains energy fast
    res0, *_ = _heave_oscillator(0.01, periods=3, extrapolate=False)
    _, energy_error0 = _period_and_energy(res0, m, k)
    assert energy_error0[-1] > 0.05


def test_damped_heave_settles_at_static_equilibrium():
    m, k = 1433.13, 44000.0
    c = 2 * 0.2 * math.sqrt(k * m)   # 20 % of critical
    res, *_ = _heave_oscillator(0.01, periods=25, damping=c)
    assert res["ship.state.z"][-1] == pytest.approx(-m * 9.81 / k, abs=1e-8)
