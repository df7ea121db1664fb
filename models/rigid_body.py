"""The ship rigid body: the "direct mass" of the system that owns the states.

Degrees of freedom: surge x, heave z and pitch θ (about +y, bow down positive) of the CG in the
world frame.  Sway y, roll and yaw are held at their initial values (outputs constant, their
velocities and accelerations zero); the fy, mx and mz entries of the input wrenches are ignored.

Equations of motion (world axes, moments about the CG)::

    (m + a11) ẍ = Σ fx
    (m + a33) z̈ = Σ fz − m g − c_z ż
    (I_yy + a55) θ̈ = Σ my − c_θ θ̇

Gravity m·g acts here (the hydrostatics element gives buoyancy only).  The sum Σ runs over the
named wrench input ports ``ridge``, ``hydrostatics``, ``level_ice``, ``propeller``,
``open_water`` and ``external`` (unconnected ports stay zero).  ``c_z``, ``c_θ`` are optional
linear heave/pitch (wave-radiation) damping coefficients; added masses a33, a55 default to zero.

Integrator (one communication step t → t + h, forces are known only at t): the acceleration
a(t + s) is extrapolated linearly from the accelerations at the start of this and the previous
step, ``a(t+s) = a_n + (a_n − a_{n−1}) s / h_prev``, and integrated exactly:

    v_{n+1} = v_n + a_n h + ½ (a_n − a_{n−1}) h² / h_prev
    x_{n+1} = x_n + v_n h + ½ a_n h² + (a_n − a_{n−1}) h³ / (6 h_prev)

This is the two-step Adams–Bashforth method (global error O(h²)), exact for constant and
linearly varying forces, with one force evaluation per step as a co-simulation needs.  The first
step after ``initialize`` holds the force constant (``force_extrapolation = false`` always does:
zero-order hold, first order).  Output accelerations are those of the force model at the end of
the step, ``a_n + (a_n − a_{n−1}) h / h_prev``, until :meth:`ShipRigidBody.evaluate` (the FMU
calls it when a master sets new forces before reading the outputs) replaces them by the
accelerations of the current forces: the accelerations are the only outputs that depend on an
input at the same instant (``output_dependencies``).

A step is committed only when it is valid: non-finite input forces, a step that is not finite
and positive, a start time before the body's time, or a result that is not finite (e.g. a
1e308 N force) or outside the state's physical range (a speed above ``MAX_SPEED`` = 100 m/s, a
pitch beyond ±pi/2: the outputs' min/max) are refused (``step`` returns False) and the body
keeps its state.
"""
from __future__ import annotations

import math

import numpy as np

from models import table9
from models.component import MAX_SPEED, RIGID_BODY_STATE, WRENCH, Component, Parameter, Port

#: Names of the wrench input ports (one per force element kind).
FORCE_PORTS = ("ridge", "hydrostatics", "level_ice", "propeller", "open_water", "external")


class ShipRigidBody(Component):
    """Surge–heave–pitch rigid body of the ship (state owner); see the module docstring.

    Input ports: ``ridge``, ``hydrostatics``, ``level_ice``, ``propeller``, ``open_water``,
    ``external`` (WRENCH each).  Output port: ``state`` (RIGID_BODY_STATE incl. accelerations).
    ``step`` refuses (returns False) on non-finite inputs.
    """

    owns_state = True
    direct_feedthrough = True  # the accelerations; pose and velocities depend on the state only
    description = "ship rigid body, surge/heave/pitch, forces in, state out"
    ports = tuple(Port(name, WRENCH, "input", f"wrench from the {name} force element")
                  for name in FORCE_PORTS) + (
        Port("state", RIGID_BODY_STATE, "output", "pose, velocity and acceleration of the CG"),
    )
    parameters = (
        Parameter("mass", table9.MASS, "kg", "ship mass m", low=1e-9),
        Parameter("added_mass_surge", table9.SURGE_ADDED_MASS, "kg", "surge added mass a11", low=0.0),
        Parameter("added_mass_heave", 0.0, "kg", "heave added mass a33", low=0.0),
        Parameter("added_inertia_pitch", 0.0, "kg.m2", "pitch added inertia a55", low=0.0),
        Parameter("gyration_radius_y", table9.GYRATION_RADIUS_Y, "m",
                  "pitch radius of gyration k_yy; I_yy = m k_yy^2 (default 0.25 L_wl)", low=1e-9),
        Parameter("heave_damping", 0.0, "N.s/m", "linear heave damping c_z", low=0.0),
        Parameter("pitch_damping", 0.0, "N.m.s/rad", "linear pitch damping c_theta", low=0.0),
        Parameter("g", table9.G, "m/s2", "gravitational acceleration (0: no gravity)", low=0.0),
        Parameter("free_heave", True, "", "false: heave held at z0", type=bool),
        Parameter("free_pitch", True, "", "false: pitch held at pitch0", type=bool),
        Parameter("force_extrapolation", True, "",
                  "true: linear force extrapolation (2nd order); false: zero-order hold", type=bool),
        Parameter("x0", table9.INITIAL_CG[0], "m", "initial CG x"),
        Parameter("y0", table9.INITIAL_CG[1], "m", "CG y (held)"),
        Parameter("z0", table9.INITIAL_CG[2], "m", "initial CG z"),
        Parameter("pitch0", 0.0, "rad", "initial pitch", low=-math.pi / 2, high=math.pi / 2),
        Parameter("vx0", table9.INITIAL_VELOCITY[0], "m/s", "initial surge velocity",
                  low=-MAX_SPEED, high=MAX_SPEED),
        Parameter("vz0", 0.0, "m/s", "initial heave velocity", low=-MAX_SPEED, high=MAX_SPEED),
        Parameter("wy0", 0.0, "rad/s", "initial pitch rate"),
    )

    def __init__(self, **params):
        super().__init__(**params)
        p = self.p
        self.inertia_yy = p["mass"] * p["gyration_radius_y"] ** 2
        self._inertias = (p["mass"] + p["added_mass_surge"], p["mass"] + p["added_mass_heave"],
                          self.inertia_yy + p["added_inertia_pitch"])
        self._reset_state()

    def _reset_state(self):
        p = self.p
        # generalised coordinates q = (x, z, pitch) and their rates
        self.q = [p["x0"], p["z0"], p["pitch0"]]
        self.dq = [p["vx0"], p["vz0"] if p["free_heave"] else 0.0,
                   p["wy0"] if p["free_pitch"] else 0.0]
        self.acc = [0.0, 0.0, 0.0]
        self._previous_acc = None  # (time, accelerations at that time)

    @classmethod
    def output_dependencies(cls) -> dict[str, tuple[str, ...]]:
        """ax depends on every port's fx, az on fz, alpha_y on my; pose and velocities on the
        state only."""
        acc = {"state.ax": "fx", "state.az": "fz", "state.alpha_y": "my"}
        return {name: tuple(f"{port}.{acc[name]}" for port in FORCE_PORTS) if name in acc else ()
                for name in cls.output_names()}

    def get_state(self) -> dict:
        state = super().get_state()
        state["q"] = np.array(self.q, dtype=float)
        state["dq"] = np.array(self.dq, dtype=float)
        state["acc"] = np.array(self.acc, dtype=float)
        has_previous = self._previous_acc is not None
        state["has_previous_acc"] = has_previous
        state["previous_acc_time"] = float(self._previous_acc[0]) if has_previous else 0.0
        state["previous_acc"] = (np.array(self._previous_acc[1], dtype=float) if has_previous
                                 else np.zeros(3))
        return state

    def set_state(self, state: dict) -> None:
        super().set_state(state)
        self.q = [float(x) for x in np.asarray(state["q"], dtype=float)]
        self.dq = [float(x) for x in np.asarray(state["dq"], dtype=float)]
        self.acc = [float(x) for x in np.asarray(state["acc"], dtype=float)]
        if bool(state["has_previous_acc"]):
            self._previous_acc = (float(state["previous_acc_time"]),
                                  [float(x) for x in np.asarray(state["previous_acc"], dtype=float)])
        else:
            self._previous_acc = None

    def accelerations(self) -> list[float] | None:
        """Generalised accelerations (ẍ, z̈, θ̈) from the current inputs and state; None when an
        input is not finite."""
        v, p = self.values, self.p
        fx = fz = my = 0.0
        for port in FORCE_PORTS:
            fx += v[f"{port}.fx"]
            fz += v[f"{port}.fz"]
            my += v[f"{port}.my"]
        if not (math.isfinite(fx) and math.isfinite(fz) and math.isfinite(my)):
            return None
        fz -= p["mass"] * p["g"] + p["heave_damping"] * self.dq[1]
        my -= p["pitch_damping"] * self.dq[2]
        acc = [fx / self._inertias[0], fz / self._inertias[1], my / self._inertias[2]]
        if not all(math.isfinite(a) for a in acc):
            return None
        if not p["free_heave"]:
            acc[1] = 0.0
        if not p["free_pitch"]:
            acc[2] = 0.0
        return acc

    def _write_outputs(self):
        p, v = self.p, self.values
        x, z, pitch = self.q
        vx, vz, wy = self.dq
        ax, az, alpha_y = self.acc
        out = dict(x=x, y=p["y0"], z=z, roll=0.0, pitch=pitch, yaw=0.0, vx=vx, vy=0.0, vz=vz,
                   wx=0.0, wy=wy, wz=0.0, ax=ax, ay=0.0, az=az, alpha_x=0.0, alpha_y=alpha_y,
                   alpha_z=0.0)
        for name, value in out.items():
            v[f"state.{name}"] = value

    def initialize(self, t0: float = 0.0) -> None:
        super().initialize(t0)
        self._reset_state()
        acc = self.accelerations()
        if acc is None:
            raise ValueError("ShipRigidBody: input wrenches at t0 must be finite")
        self.acc = acc
        self._write_outputs()

    def evaluate(self) -> None:
        """Accelerations of the current forces and state (no time advance); left unchanged
        when a force is not finite."""
        acc = self.accelerations()
        if acc is None:
            return
        self.acc = acc
        v = self.values
        v["state.ax"], v["state.az"], v["state.alpha_y"] = acc

    def step(self, t: float, dt: float) -> bool:
        self.refusal_reason = None
        if not (math.isfinite(t) and math.isfinite(dt) and dt > 0.0):
            return False
        acc = self.accelerations()
        if acc is None:
            return False
        if self.p["force_extrapolation"] and self._previous_acc is not None and t > self._previous_acc[0]:
            t_prev, acc_prev = self._previous_acc
            rate = [(a - b) / (t - t_prev) for a, b in zip(acc, acc_prev)]  # da/dt
        else:
            rate = [0.0, 0.0, 0.0]
        q = [self.q[i] + (self.dq[i] * dt + 0.5 * acc[i] * dt * dt + rate[i] * dt**3 / 6.0)
             for i in range(3)]
        dq = [self.dq[i] + (acc[i] * dt + 0.5 * rate[i] * dt * dt) for i in range(3)]
        acc_end = [a + r * dt for a, r in zip(acc, rate)]
        if not all(math.isfinite(x) for x in q + dq + acc_end + rate):
            return False  # e.g. a 1e308 N force: refuse and keep the last valid state
        if not (abs(dq[0]) <= MAX_SPEED and abs(dq[1]) <= MAX_SPEED
                and abs(q[2]) <= math.pi / 2):
            # outside the state's physical range (the outputs' min/max): a blown-up coupling
            self.refusal_reason = (f"the step would give vx = {dq[0]:.4g} m/s, vz = {dq[1]:.4g} "
                                   f"m/s, pitch = {q[2]:.4g} rad: beyond |v| <= {MAX_SPEED:g} "
                                   f"m/s or |pitch| <= pi/2")
            return False
        self.q, self.dq, self.acc = q, dq, acc_end
        self._previous_acc = (t, acc)
        self.time = t + dt
        self._write_outputs()
        return True
