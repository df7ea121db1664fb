"""Monolithic ship system: self-propulsion equilibria and hydrostatic equilibrium."""
import csv
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from models import assemble_ship_system, b_series
from models import table9
from models.component import RIGID_BODY_STATE, WRENCH, Component, Parameter, Port
from models.system import write_csv
from models.propeller import self_propulsion_rate_table9

RHO, D, W, T_DED = 1000.0, 0.25, 0.2, 0.15


def net_thrust(v, n):
    """Independent T(1-t) at speed v: B-series KT at J = v(1-w)/(nD) (J in the polynomial range)."""
    J = v * (1 - W) / (n * D)
    assert 0.0 <= J <= 1.0
    return b_series(J, 1.0, 0.55, 4)[0] * RHO * n * n * D**4 * (1 - T_DED)


def ittc_resistance(v, S=table9.WETTED_SURFACE, L=5.754, k=0.1, nu=1.79e-6):
    Re = v * L / nu
    return 0.5 * RHO * S * v * v * (1 + k) * 0.075 / (math.log10(Re) - 2) ** 2


class LinearHydrostaticSpring(Component):
    """Test-only linearised hydrostatics: buoyancy ρ g (∇ − A_wp (z − z_eq)) and restoring
    moment −ρ g ∇ GM_L (θ − θ_eq); gravity is the rigid body's."""

    ports = (Port("hull", RIGID_BODY_STATE, "input"), Port("force", WRENCH, "output"))
    parameters = (Parameter("volume", 1.43313), Parameter("waterplane_area", 4.5),
                  Parameter("gm_longitudinal", 7.0), Parameter("z_eq", -0.1),
                  Parameter("pitch_eq", 0.0))

    def step(self, t, dt):
        p, v = self.p, self.values
        v["force.fz"] = RHO * 9.81 * (p["volume"] - p["waterplane_area"] * (v["hull.z"] - p["z_eq"]))
        v["force.my"] = -RHO * 9.81 * p["volume"] * p["gm_longitudinal"] * (v["hull.pitch"] - p["pitch_eq"])
        return True

    def initialize(self, t0=0.0):
        super().initialize(t0)
        self.step(t0, 0.0)


def test_assembly_builds_only_needed_components():
    assert set(assemble_ship_system({"propeller", "open_water"}, {"n": 5.0}).components) == {
        "ship", "open_water", "propeller"}
    assert set(assemble_ship_system({"level_ice", "propeller"}).components) == {
        "ship", "level_ice", "propeller"}
    spring = LinearHydrostaticSpring()
    system = assemble_ship_system({"hydrostatics", "level_ice"}, components={"hydrostatics": spring})
    assert set(system.components) == {"ship", "hydrostatics", "level_ice"}
    with pytest.raises(ValueError, match="unknown"):
        assemble_ship_system({"warp_drive"})
    with pytest.raises(ValueError, match="ridge"):
        assemble_ship_system({"ridge"})
    with pytest.raises(ValueError, match="output -> input"):
        system.connect("ship.state", "level_ice.force")
    with pytest.raises(ValueError, match="connector types differ"):
        system.connect("hydrostatics.force", "level_ice.hull")


def test_open_water_run_settles_at_the_self_propulsion_root(tmp_path):
    n = 8.0
    v_root = brentq(lambda v: net_thrust(v, n) - ittc_resistance(v), 0.05, 2.5, xtol=1e-14)
    system = assemble_ship_system({"propeller", "open_water"}, {"n": n}, h=0.05)
    system.record(["ship.state.vx", "propeller.thrust", "open_water.force.fx", "ship.state.x"])
    res = system.run(600.0)
    # time constant (m + a11) / (dR/dv - dT_net/dv) ≈ 20 s: after 600 s the transient is e^-30
    assert res["ship.state.vx"][-1] == pytest.approx(v_root, rel=1e-8)
    assert res["propeller.thrust"][-1] * (1 - T_DED) == pytest.approx(-res["open_water.force.fx"][-1],
                                                                      rel=1e-7)
    assert 0.37 < res["ship.state.vx"][-1] and np.all(np.diff(res["ship.state.vx"]) >= 0)
    path = tmp_path / "run.csv"
    write_csv(res, path, {"time": "time", "x": "ship.state.x", "vx": "ship.state.vx"})
    rows = list(csv.reader(open(path)))
    assert rows[0] == ["time", "x", "vx"] and len(rows) == len(res["time"]) + 1
    assert float(rows[-1][2]) == res["ship.state.vx"][-1]


def test_fitted_level_ice_holds_0p37_and_recovers_from_a_perturbation():
    n = self_propulsion_rate_table9()
    assert net_thrust(0.37, n) == pytest.approx(264.32 * 0.37 + 140.60, rel=1e-10)
    system = assemble_ship_system({"level_ice", "propeller"}, {"n": n}, h=0.02)
    system.record(["ship.state.vx"])
    held = system.run(20.0)["ship.state.vx"]
    # exact equilibrium at the start: only round-off may move it
    assert np.max(np.abs(held - 0.37)) < 1e-12
    # released at 0.30 m/s it returns to 0.37: time constant ≈ (m+a11)/(264 + dT/dv) ≈ 5 s
    system = assemble_ship_system({"level_ice", "propeller"}, {"n": n, "ship": {"vx0": 0.30}}, h=0.02)
    system.record(["ship.state.vx"])
    vx = system.run(200.0)["ship.state.vx"]
    assert vx[-1] == pytest.approx(0.37, rel=1e-9)
    assert np.all(np.diff(vx) >= 0)


def test_released_off_equilibrium_heave_and_pitch_settle():
    spring = LinearHydrostaticSpring(z_eq=-0.1, pitch_eq=0.0)
    m = table9.MASS
    k_z = RHO * 9.81 * 4.5
    k_theta = RHO * 9.81 * 1.43313 * 7.0
    ship = {"heave_damping": 2 * 0.2 * math.sqrt(k_z * m),                    # 20 % of critical
            "pitch_damping": 2 * 0.2 * math.sqrt(k_theta * table9.INERTIA_YY),
            "pitch0": 0.02}
    n = self_propulsion_rate_table9()
    system = assemble_ship_system({"hydrostatics", "level_ice", "propeller"}, {"n": n, "ship": ship},
                                  h=0.01, components={"hydrostatics": spring})
    system.record(["ship.state.z", "ship.state.pitch", "ship.state.vx"])
    res = system.run(40.0)
    # equilibrium: buoyancy ρ g ∇ at z_eq equals m g (∇ = m/ρ), moment zero at θ = 0
    z_eq = -0.1 + (1.43313 - m / RHO) / 4.5
    assert res["ship.state.z"][-1] == pytest.approx(z_eq, abs=1e-9)
    assert res["ship.state.pitch"][-1] == pytest.approx(0.0, abs=1e-9)
    assert res["ship.state.vx"][-1] == pytest.approx(0.37, rel=1e-7)
    assert abs(res["ship.state.z"][0] - z_eq) > 0.019   # it really started off equilibrium


def test_with_the_hydrostatic_table_the_ship_floats_to_its_equilibrium():
    from models.hydrostatics import default_table, equilibrium

    table = default_table()
    eq = equilibrium(table, table9.MASS)
    # damping at 20 % of critical from the table's own stiffnesses (waterplane, GM_L)
    dz = 1e-4
    waterplane = (table.volume_moments(eq.z - dz, eq.pitch, 0)[0]
                  - table.volume_moments(eq.z + dz, eq.pitch, 0)[0]) / (2 * dz)
    k_z, k_theta = RHO * 9.81 * waterplane, RHO * 9.81 * eq.volume * eq.gm_l
    ship = {"heave_damping": 0.4 * math.sqrt(k_z * table9.MASS),
            "pitch_damping": 0.4 * math.sqrt(k_theta * table9.INERTIA_YY),
            "z0": eq.z + 0.02, "pitch0": eq.pitch + 0.02}
    n = self_propulsion_rate_table9()
    system = assemble_ship_system({"hydrostatics", "level_ice", "propeller"},
                                  {"n": n, "ship": ship}, h=0.01)
    system.record(["ship.state.z", "ship.state.pitch", "ship.state.vx", "hydrostatics.force.fz"])
    res = system.run(30.0)
    assert res["ship.state.z"][-1] == pytest.approx(eq.z, abs=1e-8)
    assert res["ship.state.pitch"][-1] == pytest.approx(eq.pitch, abs=1e-8)
    # at rest buoyancy carries the weight; the bound is the heave bound above times k_z
    assert abs(res["hydrostatics.force.fz"][-1] - table9.MASS * 9.81) <= k_z * 1e-8
    assert res["ship.state.vx"][-1] == pytest.approx(0.37, rel=1e-7)
