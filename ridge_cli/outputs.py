"""A command's outputs as one transaction (issue 19): every output path is checked before the
run starts, each output is written to a hidden temporary file (or folder) next to it, and all of
them are moved into place together only when the whole command has succeeded; a failure or
Ctrl-C removes the temporaries and leaves nothing behind. The temporaries are only named before
the run, never created: the writers create them at the end (VTK frames: as the run goes).

Overwrite policy (every command, :data:`OVERWRITE_NOTE`, shown by every command's ``--help``): an
existing output file is replaced without asking, once the command has succeeded (never before: a
failed run keeps the old file).
"""
from __future__ import annotations

import os
import secrets
import shutil
import tempfile
from pathlib import Path

from ridge_cli.errors import CliError

__all__ = ["Outputs", "check_output_path", "OVERWRITE_NOTE"]

OVERWRITE_NOTE = ("Overwrite policy (every ridge command): an existing output file is "
                  "overwritten without asking, but only once the new one is complete, so a "
                  "failed or interrupted run leaves the old file (and no temporary file); an "
                  "output folder is added to, files of the same name replaced (study and sweep "
                  "continue the runs already in theirs).")


def _error(message):
    return CliError(message)


def _existing_ancestor(path: Path) -> Path:
    p = path.parent
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output_path(path: Path, option: str, *, folder: bool = False) -> Path:
    """Refuse (CliError naming the option) an output path that cannot be written: a directory
    where a file is wanted (or a file where a folder is), a path under a file, a place without
    write permission. Returns the nearest existing folder (where the temporary goes)."""
    path = Path(path)
    if folder:
        if path.exists() and not path.is_dir():
            raise _error(f"{option}: {str(path)!r} is a file, not a folder")
    elif path.is_dir():
        raise _error(f"{option}: {str(path)!r} is a folder, not a file")
    elif (path.exists() or path.is_symlink()) and not path.is_file():
        # a named pipe, a socket, a device or a symbolic-link loop: the finished output would
        # be moved over it (a dangling link is replaced, as an existing file is)
        from dem_core.engine.errors import not_a_file
        what = not_a_file(path)
        if not what.startswith("a symbolic link to "):
            raise _error(f"{option}: {str(path)!r} is {what}; give a file name")
    base = path if folder and path.is_dir() else _existing_ancestor(path)
    if not base.is_dir():
        raise _error(f"{option}: {str(path)!r} lies under {str(base)!r}, which is a file")
    try:
        fd, probe = tempfile.mkstemp(prefix=".ridge-probe.", dir=base)
    except OSError as exc:
        raise _error(f"{option}: cannot write to {str(base)!r} ({exc.strerror or exc})") \
            from None
    os.close(fd)
    os.unlink(probe)
    return base


class Outputs:
    """Use as ``with Outputs() as out: tmp = out.file(path, "-o"); ...; out.commit()``."""

    def __init__(self):
        self._staged: list[tuple[Path, Path, bool]] = []   # (temporary, target, is folder)
        self._targets: dict[Path, str] = {}

    def _claim(self, target: Path, option: str):
        key = Path(os.path.abspath(target))
        if key in self._targets:
            raise _error(f"{option}: {str(target)!r} is also the {self._targets[key]} output")
        self._targets[key] = option

    def reserve(self, target, option: str) -> Path:
        """Check a path the command writes itself (a checkpoint) without staging it."""
        target = Path(target)
        self._claim(target, option)
        check_output_path(target, option)
        return target

    def _planned(self, base: Path, target: Path) -> Path:
        """A free hidden name next to the output; nothing is created before the writer writes
        (so even SIGKILL during the run leaves no file behind)."""
        while True:
            tmp = base / f".{target.name}.{os.getpid()}-{secrets.token_hex(4)}{target.suffix}"
            if not tmp.exists():
                return tmp

    def file(self, target, option: str) -> Path:
        """Check ``target`` and return the temporary path to write instead (not created)."""
        target = Path(target)
        self._claim(target, option)
        base = check_output_path(target, option)
        tmp = self._planned(base, target)
        self._staged.append((tmp, target, False))
        return tmp

    def folder(self, target, option: str) -> Path:
        """Check ``target`` (a folder, may exist) and return the temporary folder to fill (not
        created: the first file written into it creates it)."""
        target = Path(target)
        self._claim(target, option)
        base = check_output_path(target, option, folder=True)
        parent = target.parent if target.is_dir() else base
        tmp = self._planned(parent, target)
        self._staged.append((tmp, target, True))
        return tmp

    def commit(self):
        """Move every staged output onto its target (parents created as needed)."""
        missing = [str(target) for tmp, target, is_folder in self._staged
                   if not is_folder and not tmp.is_file()]
        if missing:            # checked before anything moves: all outputs or none
            raise OSError(f"output(s) not written: {', '.join(missing)}")
        for tmp, target, is_folder in self._staged:
            if not tmp.exists():         # a folder nothing was written into
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            if not is_folder:
                umask = os.umask(0)
                os.umask(umask)
                os.chmod(tmp, 0o666 & ~umask)
                os.replace(tmp, target)
            elif not target.exists():
                os.replace(tmp, target)
            else:
                for item in sorted(tmp.iterdir()):
                    os.replace(item, target / item.name)
                tmp.rmdir()
        self._staged = []

    def discard(self):
        for tmp, _, is_folder in self._staged:
            if is_folder:
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                tmp.unlink(missing_ok=True)
        self._staged = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.discard()
        return False
