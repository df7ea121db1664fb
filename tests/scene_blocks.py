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
