"""Modelica-style ship components (plain Python classes with typed ports; each also an FMU)."""
from models.component import (  # noqa: F401
    RIGID_BODY_STATE,
    WRENCH,
    Component,
    Connector,
    Parameter,
    Port,
    Variable,
)
