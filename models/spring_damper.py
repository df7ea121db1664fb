"""Small general-purpose force elements (Modelica ``SpringDamper`` analogues).

:class:`LinearSpringDamper` is a six-degree-of-freedom linear spring and damper between a
rigid body's centre of gravity and a fixed anchor pose in the world: the analogue of
``Modelica.Mechanics.Translational.Components.SpringDamper`` (and its rotational twin) with
one flange fixed.  Typical uses: a soft mooring or towing-carriage restraint in a basin
scene, a heave/pitch spring in a decay test, and a force element with a closed-form
response for checking the co-simulation coupling and the FMU adapter.
"""
from __future__ import annotations

import math

from models.component import RIGID_BODY_STATE, WRENCH, Parameter, Port
from models.interfaces import ForceElement

_AXES = ("x", "y", "z")
_ANGLES = ("roll", "pitch", "yaw")


def _parameters() -> tuple[Parameter, ...]:
    pars = []
    for axis in _AXES:
        pars.append(Parameter(f"stiffness_{axis}", 0.0, "N/m",
                              f"translational spring stiffness along world {axis}", low=0.0))
    for axis in _AXES:
        pars.append(Parameter(f"damping_{axis}", 0.0, "N.s/m",
                              f"translational damping coefficient along world {axis}", low=0.0))
    for angle in _ANGLES:
        pars.append(Parameter(f"stiffness_{angle}", 0.0, "N.m/rad",
                              f"rotational spring stiffness on the {angle} angle", low=0.0))
    for axis in _AXES:
        pars.append(Parameter(f"damping_w{axis}", 0.0, "N.m.s/rad",
                              f"rotational damping on the angular velocity about world {axis}",
                              low=0.0))
    for axis in _AXES:
        pars.append(Parameter(f"anchor_{axis}", 0.0, "m",
                              f"anchor (unstretched) CG position, world {axis}"))
    for angle in _ANGLES:
        pars.append(Parameter(f"anchor_{angle}", 0.0, "rad",
                              f"anchor (unstretched) {angle} angle", low=-math.pi, high=math.pi))
    pars.append(Parameter("enabled", True, "", "false: the element is released (zero wrench)",
                          type=bool))
    return tuple(pars)


class LinearSpringDamper(ForceElement):
    """Linear spring-damper from a rigid body's CG to a fixed anchor pose (world frame).

    Wrench on the body (world axes, moment about its CG)::

        f_i = -k_i (x_i - anchor_i) - c_i v_i                 i in x, y, z     [N]
        m_x = -k_roll  (roll  - anchor_roll)  - c_wx w_x                        [N.m]
        m_y = -k_pitch (pitch - anchor_pitch) - c_wy w_y
        m_z = -k_yaw   (yaw   - anchor_yaw)   - c_wz w_z

    The rotational spring acts on the Tait-Bryan angles, so it is a small-angle (linearised)
    restoring moment: exact for rotation about one axis at a time, approximate when several
    angles are large together.  The angle error is wrapped to (-pi, pi].  Outputs are a pure
    function of the inputs at the time of the call (no internal state); ``step`` refuses
    (returns False, fmi2Discard in the FMU) when any input is NaN or infinite.
    """

    description = "six-DOF linear spring-damper from a rigid body's CG to a fixed world anchor"
    # the pose and velocity (the accelerations are only checked to be finite)
    feedthrough_inputs = tuple(f"body.{name}" for name in ("x", "y", "z", "roll", "pitch", "yaw",
                                                           "vx", "vy", "vz", "wx", "wy", "wz"))
    ports = (
        Port("body", RIGID_BODY_STATE, "input", "state of the restrained body"),
        Port("wrench", WRENCH, "output", "spring-damper force and moment on the body"),
    )
    parameters = _parameters()

    def _compute(self) -> bool:
        v = self.values
        p = self.p
        inputs = [v[name] for name in self.input_names()]
        if not all(math.isfinite(value) for value in inputs):
            return False
        if not p["enabled"]:
            for name in ("fx", "fy", "fz", "mx", "my", "mz"):
                v[f"wrench.{name}"] = 0.0
            return True
        out = {}
        for axis in _AXES:
            out[f"wrench.f{axis}"] = (-p[f"stiffness_{axis}"] * (v[f"body.{axis}"] - p[f"anchor_{axis}"])
                                      - p[f"damping_{axis}"] * v[f"body.v{axis}"])
        for axis, angle in zip(_AXES, _ANGLES):
            error = v[f"body.{angle}"] - p[f"anchor_{angle}"]
            error = math.remainder(error, 2.0 * math.pi)  # wrap to [-pi, pi]
            out[f"wrench.m{axis}"] = (-p[f"stiffness_{angle}"] * error
                                      - p[f"damping_w{axis}"] * v[f"body.w{axis}"])
        if not all(math.isfinite(x) for x in out.values()):
            return False  # e.g. x = 1e308: the wrench overflows; keep the last one
        v.update(out)
        return True

    def _initial_error(self, t0: float) -> str:
        return ("LinearSpringDamper: initial body state contains NaN or infinite values, or "
                "gives a non-finite wrench")
