"""The dense pack on shared cores (issue 14 item 4): its rate alone and beside one busy
single-thread process, at 2 threads, 1 thread and with the engine's thread tuner.

    python benchmarks/shared_cores.py [--n 1000] [--steps 100] [--repeat 3]

Each case runs benchmarks/dense_pack.py in a fresh process (wet pack, --settle 0.1); the busy
process is a pure-Python loop started before and killed after the case. Prints one line per
case and the tuner's rate beside the busy process against the 1-thread rate there (the issue's
target: at least the 1-thread rate). Meant for an otherwise idle 2-core machine.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _run(args, threads, busy):
    env = dict(os.environ)
    env.pop("NUMBA_NUM_THREADS", None)
    extra = ["--tuner"] if threads == "tuner" else []
    if threads != "tuner":
        env["NUMBA_NUM_THREADS"] = str(threads)
    spinner = (subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None)
    try:
        out = subprocess.run([sys.executable, str(HERE / "dense_pack.py"), "--n", str(args.n),
                              "--steps", str(args.steps), "--repeat", str(args.repeat),
                              "--settle", "0.1", *extra], env=env, capture_output=True,
                             text=True, check=True)
    finally:
        if spinner is not None:
            spinner.kill()
            spinner.wait()
    return json.loads(out.stdout.strip().splitlines()[-1])["particle_steps_per_s"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    rates = {}
    for busy in (False, True):
        for threads in (2, 1, "tuner"):
            rate = _run(args, threads, busy)
            rates[(busy, threads)] = rate
            print(f"{'beside a busy process' if busy else 'alone':22s} threads {threads!s:5s}: "
                  f"{rate:8d} particle-steps/s", flush=True)
    ratio = rates[(True, "tuner")] / rates[(True, 1)]
    print(f"beside a busy process: tuner / 1 thread = {ratio:.2f} (target >= 1), "
          f"2 threads / 1 thread = {rates[(True, 2)] / rates[(True, 1)]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
