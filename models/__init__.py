"""Modelica-style ship components (plain Python classes with typed ports; each also an FMU).

Components are imported lazily (module ``__getattr__``) so that loading one component's FMU
does not import every other component's dependencies.
"""
from importlib import import_module

from models.component import (  # noqa: F401
                              RIGID_BODY_STATE,
                              WRENCH,
                              Component,
                              Connector,
                              Parameter,
                              Port,
                              Variable,
                              )

_LAZY = {
    "FittedIceResistance": "models.level_ice",
    "LevelIceResistance": "models.level_ice",
    "OpenWaterResistance": "models.open_water",
    "lindqvist": "models.level_ice",
    "Propeller": "models.propeller",
    "b_series": "models.propeller",
    "self_propulsion_rate": "models.propeller",
    "ShipRigidBody": "models.rigid_body",
    "System": "models.system",
    "assemble_ship_system": "models.system",
    "Hydrostatics": "models.hydrostatics",
    "HydrostaticTable": "models.hydrostatics",
    "load_hull": "models.hull",
    "SurgeResistance": "models.interfaces",
    "LinearSpringDamper": "models.spring_damper",
}

__all__ = ["RIGID_BODY_STATE", "WRENCH", "Component", "Connector", "Parameter", "Port",
           "Variable", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'models' has no attribute {name!r}")
