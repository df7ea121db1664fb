"""Errors raised by the DEM engine."""
from __future__ import annotations

__all__ = ["SimulationError", "not_a_file"]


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
        scene domain"`` or ``"speed beyond the loads"`` (:class:`dem_core.simulation.Simulation`'s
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
