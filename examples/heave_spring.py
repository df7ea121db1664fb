"""Example system: the Table 9 ship's rigid body on a linear heave spring (no water), two
components connected port to port -- the smallest complete system of models/.

    python examples/heave_spring.py [--h 0.01] [--periods 5]

Prints the measured oscillation period against the closed form 2 pi sqrt(m / k) (gravity only
shifts the equilibrium to z = -m g / k). The same two classes run as FMUs (`ridge fmus`).
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from models.rigid_body import ShipRigidBody
from models.spring_damper import LinearSpringDamper
from models.system import System


def main(argv=None) -> float:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--h", type=float, default=0.01, help="step in s")
    parser.add_argument("--periods", type=float, default=5.0)
    args = parser.parse_args(argv)
    m, k = 1433.13, 44000.0  # kg (Table 9 mass), N/m
    system = System(args.h)
    system.add("ship", ShipRigidBody(mass=m, x0=0.0, z0=0.0, vx0=0.0, free_pitch=False))
    system.add("spring", LinearSpringDamper(stiffness_z=k))
    system.connect("ship.state", "spring.body")
    system.connect("spring.wrench", "ship.external")
    system.record(["ship.state.z"])
    period = 2.0 * math.pi * math.sqrt(m / k)
    res = system.run(args.periods * period)
    u = res["ship.state.z"] + m * 9.81 / k
    t = res["time"]
    up = np.nonzero((u[:-1] < 0) & (u[1:] >= 0))[0]
    crossings = t[up] - u[up] * (t[up + 1] - t[up]) / (u[up + 1] - u[up])
    measured = float(np.mean(np.diff(crossings)))
    print(f"heave period: measured {measured:.5f} s, closed form {period:.5f} s "
          f"(relative difference {measured / period - 1:+.2e}, h = {args.h} s)")
    return measured


if __name__ == "__main__":
    main()
