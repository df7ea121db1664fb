"""The one list of ship components exported as FMUs (``ridge fmus`` builds each of them).

Entries are ``"package.module:ClassName"`` paths of :class:`models.component.Component`
subclasses; class names must be unique (they name the FMU file and its model identifier).
Order: the state owner first, then the force elements.
"""

SHIP_COMPONENTS: tuple[str, ...] = (
    "models.rigid_body:ShipRigidBody",
    "models.hydrostatics:Hydrostatics",
    "models.level_ice:LevelIceResistance",
    "models.level_ice:FittedIceResistance",
    "models.open_water:OpenWaterResistance",
    "models.propeller:Propeller",
    "models.spring_damper:LinearSpringDamper",
)
