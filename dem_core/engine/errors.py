"""Errors raised by the DEM engine."""
from __future__ import annotations

__all__ = ["SimulationError", "not_a_file", "MAX_NESTING", "nesting_error", "too_deep",
           "expand_user"]


class SimulationError(RuntimeError):
    """The simulation state became invalid; the run stops instead of producing garbage.

    Attributes
    ----------
    particle : int
        Index of the offending body (-1 when no single body is to blame).
    time : float
        Simulated time in s at which the problem was detected.
    cause : str
        Short machine-friendly cause: ``"non-finite state"``, ``"deep overlap"``, ``"outside the
        scene domain"`` or ``"speed beyond the loads"`` (:class:`dem_core.engine.simulation.Simulation`'s
        guard), or one named by the run that raised it.
    detail : str
        Human-readable detail (value found, limit).
    """

    def __init__(self, particle: int, time: float, cause: str, detail: str = ""):
        self.particle = int(particle)
        self.time = float(time)
        self.cause = cause
        self.detail = detail
        message = f"particle {self.particle} at t = {self.time:.6g} s: {cause}"
        if detail:
            message += f" ({detail})"
        super().__init__(message)

    def __reduce__(self):
        # rebuilt from its fields: a study worker's or a Dask worker's error crosses to the
        # parent process by pickle (the default would call __init__ with the message alone)
        return (type(self), (self.particle, self.time, self.cause, self.detail))


def not_a_file(path) -> str:
    """Why ``path`` cannot be read as a regular file, in the user's words (a folder, a named
    pipe, a device, a symbolic-link loop, a dangling link, no such file, no permission):
    "no such file" for all of them hid the cause (issue 33)."""
    import errno
    import os
    import stat
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "a symbolic link loop (the link leads back to itself)"
        if exc.errno == errno.ENOENT and os.path.islink(path):
            return f"a symbolic link to {os.readlink(path)!r}, which does not exist"
        if exc.errno == errno.ENOENT:
            return "no such file"
        if exc.errno == errno.ENOTDIR:
            return "no such file (a part of the path is a file, not a folder)"
        if exc.errno == errno.EACCES:
            return "not readable (permission denied on the path)"
        if exc.errno == errno.ENAMETOOLONG:
            return "the path is too long"
        return f"cannot be read ({exc.strerror or exc})"
    if stat.S_ISDIR(mode):
        return "a folder, not a file"
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO), not a regular file"
    if stat.S_ISSOCK(mode):
        return "a socket, not a regular file"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device, not a regular file"
    return "not a regular file"


#: the deepest nesting of arrays and tables (TOML) or of arrays and objects (JSON) that a scene,
#: a sweep file or a ridge file's metadata may have; the shipped files nest at most 5 deep, and
#: a few kB of brackets 900 deep made the parsers fail with a RecursionError (issue 33)
MAX_NESTING = 32


def nesting_error(data, limit: int = MAX_NESTING) -> str | None:
    """None, or why ``data`` (parsed TOML / JSON: dicts, lists, scalars) nests too deep;
    walked without recursion."""
    stack = [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, dict):
            children = value.values()
        elif isinstance(value, (list, tuple)):
            children = value
        else:
            continue
        if depth > limit:
            return f"arrays and tables nested more than {limit} deep"
        stack.extend((child, depth + 1) for child in children)
    return None


def too_deep(where: str, limit: int = MAX_NESTING) -> str:
    """The message for a file whose parser ran out of recursion (nested far beyond ``limit``)."""
    return f"{where}: arrays and tables nested more than {limit} deep (far more: the parser " \
           f"gave up); flatten the file"


def expand_user(value: str):
    """``Path(value).expanduser()``, or ValueError naming the value when its ``~user`` has no
    home folder here (pathlib raised RuntimeError 'Could not determine home directory')."""
    from pathlib import Path
    try:
        return Path(value).expanduser()
    except RuntimeError:
        head = str(value).split("/", 1)[0]
        who = f"no user {head[1:]!r} on this machine" if len(head) > 1 else \
            "the home folder (HOME) is not known here"
        raise ValueError(f"{str(value)!r}: {head}/ names a home folder, and {who}; give the "
                         f"path without ~") from None
