"""TOML blocks shared by the test scenes: the effects list and the Table 8 ice material lines
(density, moduli, strengths, force coefficients), so the test scenes differ only where they mean
to (profile, rubble, punch, creation length)."""

EFFECTS = """effects = ["gravity", "buoyancy", "drag", "damping", "cohesion", "friction", "ridge_contact",
           "level_ice"]"""

# Table 8 ice and force coefficients; frac 0.2 (Table 8: 0.1) halves the steps of a test run
TABLE8_ICE = """ice_density = 900.0
young_modulus = 90900.0
bending_strength = 50000.0
poisson_ratio = 0.3
cohesion_coefficient = 0.0001
viscous_damping_coefficient = 2.0
normal_damping_coefficient = 0.2
tangential_dissipation_coefficient = 0.2
friction_coefficient = 1.0
frac = 0.2"""

# a 6 cm, 2 kg punch at 5 cm/s to 3 cm below the keel (small test ridges)
SMALL_PUNCH = """[punch]
diameter = 0.06
height = 0.4
mass = 2.0
speed = 0.05
start_height = 0.01
stop_depth_below_keel = 0.03
facet_count = 16"""

# a short creation and a fast 6 cm punch (20 cm/s to 2 cm below the keel): the quick CLI, study
# and sweep scenes
QUICK_PUNCH_RUN = """[creation]
method = "planes"                  # a short float-up of full-size pieces (a mould run stopped
plane_speed = 0.05                 # at 0.6 s would leave them shrunk, mid-growth)
reversal_duration = 0.5
max_time = 0.6

[punch]
diameter = 0.06
height = 0.4
mass = 2.0
speed = 0.2
start_height = 0.01
stop_depth_below_keel = 0.02
facet_count = 12

[output]
csv_every = 25"""

# the tiny ridge of the creation tests: ~90 box plates (5 x 4 x 1 cm), Table 8 ice, 45-degree
# sides (the punch_small profile scaled down)
TINY_RIDGE = """[ridge]
width_waterline = 0.36
keel_width = 0.12
keel_height = 0.12
length = 0.15
void_fraction = 0.55
rubble_thickness = 0.01
rubble_shape = "box"
box_length = 0.05
box_width = 0.04
""" + TABLE8_ICE + """
level_ice_thickness = 0.01"""

BOX_RUBBLE = """rubble_shape = "box"
box_length = 0.08
box_width = 0.08"""


def tiny_punch_scene(name: str, rubble: str = BOX_RUBBLE) -> str:
    """A short creation (stops at max_time: about 15 box or 20 polygon pieces) and a fast punch:
    plumbing, not physics; ``rubble`` the [ridge] lines of the rubble shape."""
    return f"""
[scene]
name = "{name}"
kind = "punch"
seed = 4
{EFFECTS}

[ridge]
width_waterline = 0.50
keel_width = 0.35
keel_height = 0.08
length = 0.25
void_fraction = 0.62
rubble_thickness = 0.03
{rubble}
{TABLE8_ICE}
level_ice_thickness = 0.005

{QUICK_PUNCH_RUN}
"""


#: the CLI tests' punch scene
CLI_TINY_SCENE = tiny_punch_scene("cli_tiny")
