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
from models.level_ice import (  # noqa: F401,E402
    FittedIceResistance,
    LevelIceResistance,
    OpenWaterResistance,
    lindqvist,
)
from models.propeller import Propeller, b_series, self_propulsion_rate  # noqa: F401,E402
from models.rigid_body import ShipRigidBody  # noqa: F401,E402
from models.system import System, assemble_ship_system  # noqa: F401,E402
