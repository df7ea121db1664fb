"""Example system: the Table 9 ship self-propelled in open water -- rigid body (surge only),
ITTC-1957 open-water resistance and the B-series propeller at a fixed rate, assembled from the
effects list as `ridge ship` does for a ship scene.

    python examples/open_water_self_propulsion.py [--n REV_PER_S] [--time 120]

Prints the speed reached and the force balance there: thrust x (1 - t) = resistance.
"""
from __future__ import annotations

import argparse

from models.system import assemble_ship_system


def main(argv=None) -> float:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=float, default=None,
                        help="propeller rate in rev/s (default: Table 9's self-propulsion rate "
                             "at 0.37 m/s in level ice)")
    parser.add_argument("--time", type=float, default=120.0, help="simulated time in s")
    parser.add_argument("--h", type=float, default=0.05, help="step in s")
    args = parser.parse_args(argv)
    params = {} if args.n is None else {"n": args.n}
    system = assemble_ship_system({"propeller", "open_water"}, params, h=args.h)
    system.record(["ship.state.vx", "propeller.force.fx", "open_water.force.fx"])
    res = system.run(args.time)
    v = float(res["ship.state.vx"][-1])
    prop, water = float(res["propeller.force.fx"][-1]), float(res["open_water.force.fx"][-1])
    print(f"speed after {args.time:g} s: {v:.4f} m/s; propeller fx {prop:.2f} N, open-water fx "
          f"{water:.2f} N (sum {prop + water:+.3f} N)")
    return v


if __name__ == "__main__":
    main()
