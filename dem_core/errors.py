"""Errors raised by the DEM engine."""
from __future__ import annotations

__all__ = ["SimulationError"]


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
