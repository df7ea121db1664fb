"""Entry point of the `ridge` console script.

Each subcommand lives in its own module ``ridge_cli.cmd_<name>`` exposing
``add_parser(subparsers)``; heavy imports (numba, fmpy) happen inside the
command's ``run(args)`` so ``ridge --help`` answers at once.
Only commands that work are listed in COMMANDS.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# order = order in `ridge --help`
COMMANDS = [
    "demo",
    "rubble",
    "build",
    "punch",
    "ship",
    "fmu",
    "fmus",
    "study",
    "sweep",
]


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2, no traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ridge",
        description="DEM simulation of ships and structures breaking through rubble-ice ridges.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"ridge_cli.cmd_{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"ridge {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError) as exc:
        print(f"ridge {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        # a run that cannot go on (dem_core.SimulationError, cosim.master.CosimError): one
        # line naming the cause, no traceback
        if type(exc).__name__ not in ("SimulationError", "CosimError"):
            raise
        print(f"ridge {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
