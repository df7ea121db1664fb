"""Entry point of the `ridge` console script.

Each subcommand lives in its own module ``ridge_cli.cmd_<name>`` exposing
``add_parser(subparsers)``; heavy imports (numba, fmpy) happen inside the
command's ``run(args)`` so ``ridge --help`` answers at once.
Only commands that work are listed in COMMANDS.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import sys
import warnings
from pathlib import Path

from ridge_cli.errors import CliError  # noqa: F401  (re-exported: the cmd modules import it here)

# order = order in `ridge --help`
COMMANDS = [
    "demo",
    "rubble",
    "build",
    "inspect",
    "punch",
    "ship",
    "hull",
    "fmu",
    "fmus",
    "study",
    "sweep",
]


def build_parser() -> argparse.ArgumentParser:
    from ridge_cli.outputs import OVERWRITE_NOTE
    parser = argparse.ArgumentParser(
        prog="ridge",
        description="DEM simulation of ships and structures breaking through rubble-ice ridges.",
        epilog=OVERWRITE_NOTE,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"ridge_cli.cmd_{name}").add_parser(sub)
    for command in sub.choices.values():   # one overwrite policy, stated by every command
        command.epilog = OVERWRITE_NOTE if not command.epilog else \
            f"{command.epilog} {OVERWRITE_NOTE}"
    return parser


def _named(exc, *names) -> bool:
    return any(cls.__name__ in names for cls in type(exc).__mro__)


def _one_line(exc) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


@contextlib.contextmanager
def _warnings_as_lines(command: str):
    """Warnings during a command (a sliver cutting the time step, ...) as one stderr line each."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"ridge {command}: warning: {_one_line(message)}", file=sys.stderr)

    old = warnings.showwarning
    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = old


#: the options of the commands that name files they write
_OUTPUT_OPTIONS = (("output", "-o/--output"), ("plot", "--plot"), ("ssp", "--ssp"),
                   ("vtk", "--vtk"), ("views", "--views"), ("animation", "--animation"),
                   ("checkpoint", "--checkpoint"))


def _os_error_line(exc: OSError, args) -> str:
    """One line for an OSError: a full disk (or quota) names the device's file or, when the
    error carries none (a write() into an open file), the outputs the command was writing."""
    import errno
    import os
    if exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1)):
        what = exc.strerror or ("No space left on device" if exc.errno == errno.ENOSPC
                                else "Disk quota exceeded")
        if exc.filename:
            return f"{what} writing {os.fspath(exc.filename)!r}; free space there and rerun"
        outs = [f"{flag} {os.fspath(getattr(args, name))}" for name, flag in _OUTPUT_OPTIONS
                if getattr(args, name, None) is not None]
        where = f" while writing {', '.join(outs)}" if outs else ""
        return (f"{what}{where} (the temporary folder, {os.environ.get('TMPDIR', '/tmp')}, "
                f"may be the full one); nothing was written; free space and rerun")
    return _one_line(exc)


def _remove_stale_children_folders(base: str) -> None:
    """Remove the children's folders of ridge processes that are gone (a SIGKILL cannot be
    caught: its folder stays until the next command here)."""
    import glob
    import os
    import shutil
    for folder in glob.glob(os.path.join(glob.escape(base), "ridge-children-*-*")):
        try:
            pid = int(os.path.basename(folder).split("-")[2])
        except (IndexError, ValueError):
            continue
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except OSError:
            pass


@contextlib.contextmanager
def _children_temporaries():
    """The command's child processes (the C compiler building an FMU's shim, Dask workers)
    get a TMPDIR of their own, removed when the command ends however it ends: a compiler
    killed by a second Ctrl-C left its cc*.o / cc*.s files in /tmp (found by
    benchmarks/fuzz_scenes.py). This process's own temporary folder stays where it was."""
    import os
    import shutil
    import signal
    import tempfile
    stops = {signal.SIGINT, signal.SIGTERM}
    # the folder's making and removal are not cut by a stop signal (taken right after them)
    held = signal.pthread_sigmask(signal.SIG_BLOCK, stops)
    try:
        base = tempfile.gettempdir()  # fixed before TMPDIR changes: our folders stay there
        _remove_stale_children_folders(base)
        private = tempfile.mkdtemp(prefix=f"ridge-children-{os.getpid()}-")
        before = os.environ.get("TMPDIR")
        os.environ["TMPDIR"] = private
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)
    try:
        yield
    finally:
        held = signal.pthread_sigmask(signal.SIG_BLOCK, stops)
        try:
            if before is None:
                os.environ.pop("TMPDIR", None)
            else:
                os.environ["TMPDIR"] = before
            shutil.rmtree(private, ignore_errors=True)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)


class _StopSignal(KeyboardInterrupt):
    """SIGINT or SIGTERM while the parser and the engine load (before the command's own
    handling, dem_core.engine.limits.stop_signals_raise, is in place) or after it."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(str(signum))


def _stop_at_once(signum, frame):
    raise _StopSignal(signum)


#: the exit status of the line the running command has already printed (None: none yet)
_SAID: list = [None]


def main(argv: list[str] | None = None) -> int:
    """Run one command (:func:`_command`). A stop signal from the start on is taken as the
    command takes it: while the parser and the engine load (seconds on a busy machine), one
    line and 128 + signal, nothing written; a second one while the first is reported, or once
    the command is done, changes nothing (before: a traceback, or death by the signal). ``argv``
    None (the ``ridge`` process itself): stop signals are ignored on the way out."""
    import signal
    import threading
    ours = threading.current_thread() is threading.main_thread()
    stops = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, _stop_at_once) for s in stops} if ours else {}
    _SAID[0] = None
    try:
        status = _command(argv)
        _SAID[0] = status
        return status
    except KeyboardInterrupt as exc:
        if _SAID[0] is not None:          # the command's line is out: keep its status
            return _SAID[0]
        signum = int(getattr(exc, "signum", signal.SIGINT))
        what = "interrupted" if signum == signal.SIGINT else \
            f"terminated ({signal.Signals(signum).name})"
        name = next((a for a in (sys.argv[1:] if argv is None else argv)
                     if not str(a).startswith("-")), None)
        print(f"ridge{' ' + name if name in COMMANDS else ''}: {what} before the command "
              f"started; nothing written", file=sys.stderr)
        return 128 + signum
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_IGN if argv is None else handler)


def _command(argv: list[str] | None = None) -> int:
    """Run one command. Exit status: 0 done; 2 invalid input (scene, options, files, a run
    refused before it starts); 1 a run that could not go on (SimulationError, CosimError, a
    build short of its target, an output that could not be written); 130 Ctrl-C (SIGINT), 143
    SIGTERM (what schedulers, ``timeout`` and ``docker stop`` send; handled as Ctrl-C: the
    checkpoint saved where the command has one, temporary folders removed). Every error is
    one line on stderr, never a traceback."""
    parser = build_parser()
    args = parser.parse_args(argv)
    command = args.command

    def fail(message, status):
        _SAID[0] = status
        print(f"ridge {command}: error: {message}", file=sys.stderr)
        return status

    import signal

    from dem_core.engine.limits import stop_signals_raise
    with _warnings_as_lines(command), stop_signals_raise(), _children_temporaries():
        try:
            return int(args.func(args) or 0)
        except CliError as exc:
            return fail(_one_line(exc), 2)
        except KeyboardInterrupt as exc:
            checkpoint = getattr(exc, "checkpoint", None)
            at = getattr(exc, "time", None)
            when = f" at t = {at:.6g} s" if at is not None else ""
            earlier = getattr(args, "checkpoint", None)
            if checkpoint is not None:
                tail = (f"; state saved to the checkpoint {checkpoint}: run the same command to "
                        "continue")
            elif earlier is not None and Path(earlier).is_file():
                # a second Ctrl-C (or one before the run's loop): no save now, but an earlier one
                tail = (f"; the checkpoint {earlier} holds the last saved state: run the same "
                        "command to continue from there")
            elif (command == "sweep" and getattr(args, "output", None) is not None
                  and Path(args.output).is_dir()):
                # each finished task is whole in its folder; a rerun skips it
                tail = (f"; the tasks finished so far stay in {args.output}: run the same "
                        "command to run the rest")
            else:
                tail = "; nothing written"
            signum = int(getattr(exc, "signum", signal.SIGINT))
            what = "interrupted" if signum == signal.SIGINT else \
                f"terminated ({signal.Signals(signum).name})"
            _SAID[0] = 128 + signum
            print(f"ridge {command}: {what}{when}{tail}", file=sys.stderr)
            return 128 + signum
        except (ValueError, FileNotFoundError) as exc:
            return fail(_one_line(exc), 2)
        except ArithmeticError as exc:      # ZeroDivisionError, OverflowError, ...
            return fail(f"the input's values are outside what the computation can handle "
                        f"({type(exc).__name__}: {_one_line(exc)}); check the scene's magnitudes",
                        2)
        except MemoryError:
            return fail("out of memory: the run is too large for this machine", 1)
        except RuntimeError as exc:
            # a run that cannot go on (dem_core.SimulationError, ridge_cosim.master.CosimError): one
            # line naming the cause, no traceback
            if not _named(exc, "SimulationError", "CosimError", "ShortBuildError"):
                raise
            return fail(_one_line(exc), 1)
        except OSError as exc:              # an output that cannot be written, disk full, ...
            import errno
            if exc.errno == errno.ENAMETOOLONG:      # what the user typed: invalid input
                return fail(f"{exc.filename!r}: the path is too long (a name over 255 bytes "
                            f"or a path over 4096)", 2)
            return fail(_os_error_line(exc, args), 1)


if __name__ == "__main__":
    sys.exit(main())
