"""Constants of the Table 9 ship scene (source study §4.3.1, model scale λ = 22), in one place.

Values marked *source* are Table 9; the others are choices this project makes where the source is
silent (documented at each constant).  Other modules import these rather than repeat numbers.
"""
from __future__ import annotations

# -- Table 9 (source) -----------------------------------------------------------------------
NUMBER_OF_SUBPARTS = 5
KG = 0.461                      # m, CG height above the keel (source)
WATERLINE_LENGTH = 5.754        # m (source)
BEAM = 1.045                    # m (source)
DEPTH = 0.909                   # m; Table 9's "draft" is the hull depth (SPEC §2)
MASS = 1433.13                  # kg (source)
HULL_FRICTION = 0.2             # -, ship hull friction coefficient (source)
HULL_YOUNGS_MODULUS = 200e9     # Pa (source)
INITIAL_CG = (-3.013, 1.569, -0.120)   # m, world frame (source)
INITIAL_VELOCITY = (0.37, 0.0, 0.0)    # m/s (source)
ICE_RESISTANCE_SLOPE = 264.32   # N.s/m, R_ice = 264.32 v + 140.60 (source)
ICE_RESISTANCE_INTERCEPT = 140.60  # N (source)
SCALE_FACTOR = 22.0             # λ (source)

# -- Table 10 ice (source) used by the level-ice model --------------------------------------
ICE_DENSITY = 900.0             # kg/m3 (source)
ICE_BENDING_STRENGTH = 50e3     # Pa (source)
ICE_POISSON_RATIO = 0.30        # - (source)
#: Level-ice thickness: Table 10 gives only the rubble thickness 0.0415 m; the rubble is broken
#: from level ice of that thickness, so it is taken as the level-ice thickness (choice).
LEVEL_ICE_THICKNESS = 0.0415    # m
#: Table 10's 90.9 kPa is the DEM rubble contact modulus, far too soft for plate bending; model
#: ice has E/σ_b ≈ 1000, so the level-ice plate uses E = 50 MPa (choice).
LEVEL_ICE_YOUNGS_MODULUS = 50e6  # Pa
#: Stem and waterline entrance angles of the parametric hull's defaults (choice, models.hull).
STEM_ANGLE_DEG = 30.0
ENTRANCE_ANGLE_DEG = 30.0

# -- derived -------------------------------------------------------------------------------
KEEL_Z = INITIAL_CG[2] - KG     # m, keel height in the initial pose (≈ −0.581)
DRAFT_ESTIMATE = -KEEL_Z        # m, draft at the initial pose (level trim); hydrostatics refines it
WATER_DENSITY = 1000.0          # kg/m3, model basin (SPEC §2)
G = 9.81                        # m/s2
DISPLACEMENT_VOLUME = MASS / WATER_DENSITY   # m3, at equilibrium

# -- choices (not in the source) -----------------------------------------------------------
#: Pitch radius of gyration 0.25 L_wl, the usual naval-architecture estimate.
GYRATION_RADIUS_Y = 0.25 * WATERLINE_LENGTH
INERTIA_YY = MASS * GYRATION_RADIUS_Y**2     # kg m2
#: Surge added mass: 5 % of the mass, the usual estimate for a slender hull (a11 ≈ 0.03–0.1 m).
SURGE_ADDED_MASS = 0.05 * MASS
#: Wetted surface of the default hull at its floating equilibrium, m2: the value of
#: models.hydrostatics.wetted_surface (checked in tests/models/test_hydrostatics.py). Mumford's
#: estimate S = 1.7 L T + ∇/T gives 8.15 m2 for comparison.
WETTED_SURFACE = 7.244
#: ITTC-1957 form factor (1 + k) = 1.1 for a full icebreaking bow (choice).
FORM_FACTOR = 0.1

#: Propeller (Fig. 51 not given): one Wageningen B4-55 with P/D = 1.0, D = 0.25 m (5.5 m at
#: full scale, plausible for this 127 m icebreaker); w, t typical single-screw values.
PROPELLER_DIAMETER = 0.25       # m
PROPELLER_PITCH_RATIO = 1.0     # -
PROPELLER_AREA_RATIO = 0.55     # -
PROPELLER_BLADES = 4
WAKE_FRACTION = 0.2             # -
THRUST_DEDUCTION = 0.15         # -


def fitted_ice_resistance(v: float) -> float:
    """Table 9 fitted level-ice resistance magnitude R = 264.32 v + 140.60 [N] at v ≥ 0 [m/s]."""
    return ICE_RESISTANCE_SLOPE * v + ICE_RESISTANCE_INTERCEPT

