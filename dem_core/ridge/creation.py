"""Ridge creation, the creation loop (source study §4.1, steps 3-6 of the procedure; steps 1-2,
the rubble and its grid placement, and the achieved profile: :mod:`dem_core.ridge.profile`).

Two methods (scene field ``creation.method``). "mould" (the default, assumed: the source gives
the planes) forms the keel inside walls of the target profile; "planes" is the source's
sequence, steps 3-6 below. Why the mould: with the planes the rubble floats up into a flat layer
that the planes squeeze down, which packs flat plates densely at the top (ice fraction ~0.56
against 0.45) and leaves the keel's lower third starved (Table 10 slice: 3/4-depth width
-17..-90 %, RMS shape error 13-19 % of the keel height, minutes per build); the mould puts
every piece where the profile wants ice from the start (the same slice: 3/4-depth width
within 3 %, RMS 6-8 %, ~20 s per build; docs/validation.md).

Method mould (every value assumed):

M1. Placement (:func:`dem_core.ridge.profile.mould_placement`): the pieces spread over the
    target profile on a lattice of cells shaped like the mean piece's bounding box (its spare
    cells inside the rows, not at their ends), each row's outermost pieces touching the side
    lines (side slope <= 1.9; there the mould's side lines a quarter rubble thickness outside
    the target's, :func:`dem_core.ridge.profile.mould_scene`), a triangular keel's lowest
    pieces turned parallel to a side line into its apex, each piece shrunk about its centroid
    until it fits its cell, its neighbours and the walls (start scales 0.4-1). Measured
    (docs/ridge_creation.md, 2026-12-24, night): steep box keel depth -7.8..-10.1 % ->
    -0.8..+0.8 %, RMS shape 5.5-8.6 -> 3.0-4.5 %.
M2. Walls: the level-ice underside, the end walls, the auxiliary planes at the (mould's) side
    lines (waterline traces at center_x +- width_waterline/2, friction max(mu, s) as in 3.)
    and the keel floor at z = -keel_height, all active from the start.
M3. Phase "grow": _GROW_STAGES = 10 stages of _GROW_STAGE_TIME = 0.1 s each (stage 0 at the
    start scales), the pieces' scales rising linearly to 1 (the world is rebuilt at each
    stage's scales, state and contact springs carried over), then _GROW_RELAX_TIME = 0.3 s at
    full size; gravity and buoyancy are off, the scene's friction on, so the pack stays as
    evenly spread as it was placed and jams at the scene's friction. Grown with a tenth of
    the friction, the same slice compacted by 8 % of its depth as soon as the buoyancy came on.
    With the effect ``freeze_bonds`` the bonds form here (below, "Freeze bonds").
M4. Phase "settle": the scene's effects for _SETTLE_TIME = 0.1 s inside the walls.
M5. Reversal (``reversal_cause`` "mould"): the side walls withdraw at reversal_speed, a quarter
    rubble thickness over reversal_duration (the floor stays). A full thickness let the flanks
    follow the walls (slice: 1/4-depth width +6.5 %, 1/2 -2..+3 %); the walls switched off at
    once let the keel slump (depth -7..-9 % in 2 s).
M6. Free settling (both methods, after the reversal_duration): see "Free settling" below.

Free settling (assumed; the source ends at the reversal): the creation's own walls (the
auxiliary planes or the mould's side walls, and the keel floor) are switched off and the pack
settles in the world a structure run starts from (level ice, end walls) until it is at rest:
the P95 piece speed below _REST_SPEED_FRACTION = 2 % of a flat piece's terminal rise speed
(Table 10: 5.7 mm/s) at every check for _REST_HOLD_TIME = 0.2 s, after _FREE_MIN_TIME = 0.5 s
and at most _FREE_MAX_TIME = 6 s (stats ``at_rest``, ``free_settle_time``). Why: a pack the
walls still hold is not in equilibrium; freed, the buoyant pack compacts upward and the keel's
lowest quarter empties (shipped Table 10 ridge, walls held to the end: 3/4-depth width -13.4 %
in the file, -23 / -39 % 1 / 2 s later, benchmarks/ridge_relax.py), so a ship or punch met a
ridge other than the file's report. Ended at rest, the file is what the structure meets (the
same slice run 2 s more: every figure within 4 points). The porosity this rubble settles to
under buoyancy at mu = 1 is 0.50-0.52 whatever the placement (Table 10 slice seed 2: flat
pieces 0.513, random orientations 0.502, layers staggered in y 0.507, buoyancy ramped over 1 s
0.510, 8 % more ice 0.512; docs/validation.md), against Table 10's 0.55: the prescribed
triangle at 55 % void is not an equilibrium of this rubble, and what gives is the keel's
lower half.

Freeze bonds (scene effect ``freeze_bonds``; :mod:`dem_core.engine.bonds`): a bond freezes
at every contact between two rubble pieces (the source, §4.2.2: the bonds form "when the ice
blocks come to rest after the ridge formation"): method mould as the pieces reach full size in
the mould (the end of M3: the pack at rest, jammed, no load on it yet), method planes as the
walls go off. The rest of the creation runs with them; the intact bonds go into the ridge file
and hold the keel in the structure runs whose scenes list the effect. Why in the mould, before
the buoyancy: loose, the buoyant pack compacts upward inside the standing walls and empties
the apex (Table 10 cross-section, 1.2 m, seed 2, walls held still for 2 s: 3/4-depth width
-5.7 -> -30.8 %), and bonds formed after that freeze the emptied keel (the full 3.137 m ridge,
seed 2, bonded as the walls went: 3/4-depth width -9.6 % at rest; bonded at full size:
+0.8 %, every figure within 5 %, and seeds 1 / 3 -6.1 / -11.4 %, their other figures within
5 %; the 1.2 m slice, seeds 1 / 2: -8.9 / -26.6 -> -5.4 / -7.0 %). The tip is still narrow
more often than not.

The loop is an init_fn / apply_fn pair around a state dataclass (as jax-md's simulate.py):
:func:`creation_init` gives the fixed :class:`Creation` (scene, rubble, engine, figures) and
the initial :class:`CreationState`; :func:`creation_step` runs one check interval (engine
steps, then the phase's check); :func:`creation_done` says when it has ended. A checkpoint is
the engine's state plus the state dataclass's fields (:func:`creation_checkpoint`,
:func:`creation_restore`). :func:`dem_core.ridge.builder.build_ridge` drives it (progress,
frames, checkpoints, Ctrl-C).

Method planes, continued from :mod:`dem_core.ridge.profile` (every choice the source leaves
open is marked "assumed"):

3. Planes during creation (a plane is the solid half-space n·x <= d, n pointing into the free
   region): the level-ice underside (n = -z, at z = -rho_i/rho_w h), end walls at y = 0 (n = +y)
   and y = ridge.length (n = -y), and two auxiliary planes with the keel's side slopes, normals
   (±1, 0, s)/|.|, s = (width_waterline - keel_width) / (2 keel_height), so their trace on the
   x-z plane is the trapezoid's side line. Their normal force on the rubble points inward and
   UP (the keel widens upward); their friction drags the rubble they slide along down the
   slope, since a plane moving inward moves down along its own surface relative to the rubble:
   a sliding contact's force is F_n (1 + mu s, 0, s - mu) / sqrt(1 + s^2), purely horizontal
   for mu = s. Their coefficient is therefore max(mu, s) (:func:`aux_plane_friction`; a plane
   contact takes the plane's own coefficient, dem_core.engine.forces): with the scene's mu alone a
   slope s > mu lifts the rubble against the ice, which packs the top densely and leaves the
   keel's lower part empty (Table 10, s = 2.17: the shipped ridge's keel 17 % short, nothing
   below 0.26 m of 0.314 m).
   Creation-only (assumed): a keel floor, the half-space z <= -keel_height (n = +z, the scene's
   mu), active while the planes compact (step 5).
4. Phase "float-up": the auxiliary planes are inactive; the rubble rises under buoyancy against
   the level ice. It ends (assumed rule) when 95 % of the pieces move slower than half the
   plane speed (0.5 x creation.plane_speed), or after a cap of 4 x (grid depth / terminal rise
   speed estimate) + 1 s (assumed).
5. Phase "compaction": the auxiliary planes are activated clear of the rubble, symmetric about
   the ridge's center_x (the outermost rubble vertex a gap outside the nearer plane's solid
   side; the float-up lets the rubble drift a few cm, and planes started at its own extremes
   centred the keel on the drift: 5 cm off on the shipped Table 10 ridge), and move inward,
   force-limited (assumed): each plane's speed is creation.plane_speed (horizontal speed of its
   waterline trace) times clip((1 - R/R_max) / 0.5, 0, 1), R the rubble's push along the plane
   normal and R_max = 4 (1 + mu_aux) (rho_w - rho_i) g V_solid, mu_aux = max(mu, s) (with
   2 (1 + mu) the Table 8-like steep box scene's planes stalled 3 cm short of the width at
   3.98 N of 3.93 N; with 4 (1 + mu) 0.8 cm short); a plane stops while any piece
   overlaps it by more than 20 % of its volume (exact clip). Crush hold (assumed): both planes
   stop while any piece's total overlap (with all pieces and planes: the quantity of the
   engine's guard, which stops the run at 50 % of the piece's volume) exceeds 60 % of the guard
   limit and grew by more than 0.005 in the last 0.1 s, and back off at 0.2 x plane_speed above 80 % of it. A
   steady overlap does not hold them: a piece jammed by its neighbours into the corner of an
   end wall and the level ice sat at 31 % for 20 s of the Table 10 slice whatever the planes
   did, and a hold on it stalled them 10 cm short of the width. The speeds are updated every 25
   steps. The keel floor is placed at z = -keel_height (or just below the lowest rubble vertex,
   rising to -keel_height at plane_speed, held by the crush hold): the squeeze cannot extrude the
   keel's middle below the bottom, so the rubble fills the trapezoid's bottom corners instead.
   Creation-only device (assumed; off by default): while the rubble holds both planes
   back (mean speed factor < 0.5), the friction coefficient of the rubble (pairs, level ice,
   end walls, floor; not the auxiliary planes) eases off, e-folding in 0.5 s, down to
   creation.friction_floor x mu (default 1: no easing; 0.1 was the default before the planes
   got max(mu, s) and the crush hold its growth test), so the packing
   rearranges with as much friction as still lets the planes advance; it is never
   raised again during the compaction, and it is the scene's value from the reversal on (the
   final 2 s settle with the scene's friction); changed through
   :meth:`dem_core.engine.simulation.Simulation.set_friction`.
   Why the Table 8 scenes switch it off (friction_floor = 1): the easing lets the squeezed pack
   densify instead of deepening. With the profile fill, no easing / eased:
   punch_180 (3105 pieces) keel 0.3545 m (-5.5 %) / 0.3075 m (-18 %), porosity 0.564 / 0.487,
   width at the ice underside 1.493 / 1.426 m (1.443 m), bottom 0.431 / 0.472 m (0.313 m),
   187 695 / 195 591 steps, the planes stalling 1.568 m apart (reversal on a stall, 23.7 s);
   punch_180_t50 (1237 pieces) 0.338 m (-10 %) / 0.309 m, porosity 0.5535 / 0.475, width
   1.52 / 1.401 m, bottom 0.456 / 0.445 m, 123 766 / 138 978 steps, stalling 1.658 m apart.
   A stall here is the crush hold (largest plane reaction 102-166 N of the 1110 N limit): some
   piece stays squeezed, and without the easing nothing lets it slip. The tiny test scene needs
   the easing to reach the width (without it all three seeds stall, though within 10 % in depth
   and porosity), hence the default 0.1.
   Measured history on punch_small (seed 7, 178-piece draw): the former stop/jam rule with
   frictional planes and a 10 % overlap hold reversed on a jam at 1.07 m (keel 0.21 m deep);
   frictionless planes with friction ramped 0.1 -> 1 x mu stalled at 0.97 m (0.17 m); a fixed
   0.1 mu reached the width but densified the packing to porosity ~0.42 (0.16 m).
   Why the crush hold: punch_small seed 2 (R_max with factor 4, no crush hold) stopped with a
   deep-overlap SimulationError at t = 10.35 s, 0.02 m before the width, both planes at full
   speed (push 48 / 66 N of the 131 N limit): a small piece (7.7e-6 m^3, a twelfth of the mean)
   standing on edge between the end wall y = 0 and a large piece lying flat against that wall,
   its overlap (wall 0.29 + that piece 0.21 of its volume) growing steadily for 1.5 s. The
   20 % rule watched the auxiliary planes only, and a small piece's overlap fraction under a
   given force is largest (F = Y V/Lc, Lc ~ V^(1/3): the fraction grows as V^(-2/3)).
   Why factor 2 and the floor (the tiny scene of tests/dem_core/ridge/test_ridge_builder.py):
   with factor 4 and no floor (seeds 1-5, the former depth estimator below) the keel read
   -2..+17 %: the squeeze extruded the middle below the bottom (a rounded V). After the reversal
   the pack rebounds downward (seed 3, factor 4, with the floor: 1 cm within 0.4 s; the level ice
   carried 9.5 N at the reversal against the pack's 1.7 N net buoyancy, 2.9 N 2 s later). The
   floor holds the bottom until the reversal and the halved limit halves the stored push
   (largest plane push 5.5-6.5 N instead of 7.4-12.6 N): seeds 1-10, P95 keel depth
   -3..+7 %, porosity -12..+6 % (seed 6 -12 %, the others within +-7 %); factor 4 with the floor
   gave -8..+10 % and -8..+10 %. On punch_small the rubble stays above the floor (it packs
   denser than the void fraction rather than extruding: porosity 0.50-0.52 at the reversal) and
   the crush hold acts in seeds 1 and 4 (and at one check in seed 3).
6. When their distance at the waterline equals ridge.width_waterline they stop there (phase
   "fill", assumed: the planes and the floor are a mould of the profile) while the rubble
   settles into the keel: until the keel depth (the P95 of :mod:`dem_core.ridge.profile`)
   reaches 99 % of keel_height, or has not deepened by a quarter rubble thickness for 1 s, or
   for 5 s at most. Then they reverse (§4.1, Fig. 34): the planes move outward at
   plane_speed but (assumed) no faster than one rubble thickness over the reversal_duration
   (:func:`reversal_speed`), and the floor stays (moving away, it let the squeezed pack follow
   it: punch_small keel depth +8..+10 %), so the pack relaxes without flowing after them: at
   plane_speed for 2 s the buoyant pieces rode up the retreating planes and the keel's lower
   half widened (steep box scene: +20 % at half depth, +37 % at 3/4 depth; the tiny scene:
   keel width +0.05..+0.12 m). The source reverses at the width at once, at its plane speed.
   Fallback (assumed): both planes stalled (speed factor < 0.05) for 1 s also reverse them
   (``reversal_cause`` = "width" or "stall"). creation.reversal_duration (2 s) after the
   reversal the free settling (above) begins; the run ends at rest (``terminated_by`` =
   "reversal"), or at creation.max_time (then ``terminated_by = "max_time"``). The profile at
   the reversal is recorded too (``profile_at_reversal``).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields

import numba as nb
import numpy as np

from dem_core.config.assembly import dem_effects, rubble_world_builder, scene_simulation, warn_sliver
from dem_core.io.atomic import json_clean
from dem_core.rubble.keel import estimated_piece_count
from dem_core.engine.overlap import halfspace_clip_kernel
from dem_core.ridge.profile import (PROFILE_KEYS, creation_rubble, grid_placement, keel_depth_p95,
                                    mould_placement, mould_scene, ridge_profile_statistics, side_normals,
                                    side_slope, world_vertices)
from dem_core.config.scene import Scene
from dem_core.engine.world import World

__all__ = ["Creation", "CreationState", "creation_checkpoint", "creation_done", "creation_init",
           "creation_restore", "creation_stats", "creation_step"]

_PLANE_GAP_FRACTION = 0.05   # auxiliary planes start this fraction of d_max clear of the rubble
_CHECK_STEPS = 200           # steps between phase checks
_COMPACTION_CHECK_STEPS = 25  # steps between plane-speed updates while compacting
_HOLD_OVERLAP_FRACTION = 0.20  # a plane stops while a piece overlaps it by more (assumed)
_CRUSH_HOLD = 0.6            # both planes stop while a piece's total overlap (all its contacts)
                             # exceeds this fraction of the engine's guard limit (assumed)
_CRUSH_RETREAT = 0.8         # ... and back off above this fraction (assumed)
_RETREAT_SPEED_FACTOR = 0.2  # backing-off speed / plane_speed
_CRUSH_GROWTH = 0.005        # the largest overlap fraction growing by more than this ...
_CRUSH_GROWTH_TIME = 0.1     # s ... in this time is a crush in progress
_FORCE_LIMIT_FACTOR = 4.0    # plane force limit in units of (1 + mu_aux) x net rubble buoyancy
_SLOWDOWN_START = 0.5        # planes slow down above this fraction of the force limit
_STALL_SPEED_FACTOR = 0.05   # both planes slower than this fraction of plane_speed = stalled
_STALL_TIME = 1.0            # s: planes stalled this long reverse (assumed fallback)
_FILL_MAX_TIME = 5.0         # s: the planes hold at the width at most this long (assumed)
_FILL_PATIENCE = 1.0         # s: ... and end the hold once the keel stops deepening this long
_FILL_DEEPENING = 0.25       # deepening, in rubble thicknesses, that counts as progress
_FILL_DEPTH_REACHED = 0.99   # ... or once the keel is this fraction of the target deep
_FRICTION_EASE_TIME = 0.5    # s: e-folding time of the friction while the planes are held
# method "mould" (assumed values, module docstring "Method mould")
_GROW_STAGES = 10            # growth from the start scales to full size in this many steps
_GROW_STAGE_TIME = 0.1       # s of each stage (stage 0 at the start scales)
_GROW_RELAX_TIME = 0.3       # s more at full size before the buoyancy is switched on
_SETTLE_TIME = 0.1           # s with buoyancy inside the mould before the walls withdraw
_GROW_OFF = ("gravity", "buoyancy")   # effects off while the pieces grow
_MOULD_REVERSAL_FRACTION = 0.25  # the walls withdraw this many rubble thicknesses
_REST_SPEED_FRACTION = 0.02  # at rest: the P95 piece speed below this fraction of the terminal
#                              rise speed of a flat piece (assumed; Table 10: 5.7 mm/s)
_REST_HOLD_TIME = 0.2        # s: ... at every check for this long
_FREE_MIN_TIME = 0.5         # s: the free settling lasts at least this long
_FREE_MAX_TIME = 6.0         # s: ... and at most this long (then ended, not at rest)
_FREE_TYPICAL_TIME = 4.0     # s: the progress bar's estimate of it (measured 1.9-5.7 s, 5 builds)


# --------------------------------------------------------------------------------------------
# What the creation runs on (fixed) and its state (changes each check; a checkpoint)
# --------------------------------------------------------------------------------------------
@dataclass
class Creation:
    """The fixed part of a creation (:func:`creation_init`): the scene, the rubble, the live
    engine (``world``, ``sim``: stepped in place by :func:`creation_step`) and the figures that
    do not change while it runs."""

    scene: Scene
    seed: int
    orientation: str
    n_particles: int | None          # as asked for (None: creation_rubble's volume rule)
    rubble: object
    world: World
    sim: object
    planes: dict                     # plane indices by name (static, aux_*, keel_floor)
    grid: dict                       # grid_placement's info
    dt: float                        # s, the engine's time step
    max_time: float                  # s
    float_cap: float                 # s, the float-up ends by then at the latest
    force_limit: float               # N, an auxiliary plane's largest push (docstring, step 5)
    guard_limit: float               # the engine's deep-overlap guard (fraction of a volume)
    body_friction: np.ndarray        # the scene's friction coefficients (the creation lowers
    plane_friction: np.ndarray       # them during the compaction only)
    clip_scratch: np.ndarray
    overlap_scratch: np.ndarray
    log: object = None               # callable(str) told about each phase change, or None
    method: str = "planes"           # creation.method
    start_scale: np.ndarray | None = None   # mould: each piece's start scale (-)
    stage_scale: float = 1.0         # mould: growth fraction of the world now built (0..1)
    stage_effects: tuple = ()        # the engine's effects now (the mould's growth: fewer)
    rest_speed: float = 0.0          # m/s, the free settling's rest threshold (P95 speed)

    @property
    def left(self) -> int:
        return self.planes["aux_left"]

    @property
    def right(self) -> int:
        return self.planes["aux_right"]

    @property
    def floor(self) -> int:
        return self.planes["keel_floor"]

    def waterline_distance(self) -> float:
        """Distance (m) of the auxiliary planes' traces at the waterline."""
        world = self.world
        xl = world.plane_offset[self.left] / world.plane_normal[self.left, 0]
        xr = world.plane_offset[self.right] / world.plane_normal[self.right, 0]
        return xr - xl

    def set_friction(self, fraction: float) -> None:
        """The rubble's friction (pairs, level ice, end walls, floor) at ``fraction`` of the
        scene's; the auxiliary planes keep theirs."""
        left, right = self.left, self.right
        planes_mu = self.plane_friction * fraction
        # the auxiliary planes keep their friction: sliding along a plane moving inward drags
        # the rubble down its slope, so the plane pushes inward instead of inward and up
        planes_mu[[left, right]] = self.plane_friction[[left, right]]
        # effective from the next step (Simulation.set_friction); with the scene's "friction"
        # effect off the engine stays frictionless
        self.sim.set_friction(body_friction=self.body_friction * fraction,
                              plane_friction=planes_mu)

    def set_plane_speeds(self, factors, direction: float = 1.0) -> None:
        speed = self.scene.creation.plane_speed
        self.sim.set_plane(self.left, velocity=(direction * factors[0] * speed, 0.0, 0.0))
        self.sim.set_plane(self.right, velocity=(-direction * factors[1] * speed, 0.0, 0.0))


def _saved(kind: str, default=None, factory=None):
    """A CreationState field written to checkpoints as ``kind`` (see _ENCODE / _DECODE)."""
    if factory is not None:
        return field(default_factory=factory, metadata={"saved": kind})
    return field(default=default, metadata={"saved": kind})


@dataclass
class CreationState:
    """The creation loop's own state, besides the engine's (Simulation.save_state) and the
    friction it set: a checkpoint holds exactly the ``saved`` fields (:func:`creation_checkpoint`).
    Times in s of simulated time; None: not yet."""

    phase: str = _saved("str", "float_up")   # planes: "float_up", "compaction", "fill";
    #                                          mould: "grow", "settle"; both: "reversed",
    #                                          "free"
    speed_factor: np.ndarray = _saved("array", factory=lambda: np.ones(2))  # planes' speeds
    t_stalled: float | None = _saved("optional")     # both planes stalled since
    stall_count: int = _saved("int", 0)
    max_reaction: float = _saved("float", 0.0)       # N, largest plane push seen
    max_total_overlap: float = _saved("float", 0.0)  # largest total overlap fraction seen
    crush_hold_count: int = _saved("int", 0)         # compaction checks under the crush hold
    reversal_cause: str | None = _saved("optional_str")   # "width" or "stall"
    t_float_end: float | None = _saved("optional")
    t_reverse: float | None = _saved("optional")
    start_distance: float | None = _saved("optional")     # m, planes at the float-up end
    min_friction_fraction: float = _saved("float", 1.0)
    profile_at_reversal: dict | None = _saved("json")
    last_vtk: int = _saved("int", -1)                # step of the last VTK frame (driver's)
    floor_rising: bool = _saved("bool", False)
    friction_fraction: float = _saved("float", 1.0)  # of the scene's rubble friction
    t_check: float = _saved("float", 0.0)            # time of the last compaction check
    wall_time: float = _saved("float", 0.0)          # s of wall time of earlier processes
    worst_overlap: float = _saved("float", 0.0)      # largest total overlap fraction at t_worst
    t_worst: float = _saved("float", 0.0)
    crush_growing: bool = _saved("bool", False)      # it grew in the last _CRUSH_GROWTH_TIME
    t_fill: float | None = _saved("optional")        # the planes reached the width (hold)
    t_fill_deepened: float | None = _saved("optional")   # the keel last deepened in the hold
    fill_best_depth: float = _saved("float", 0.0)    # m, deepest keel seen in the hold
    grow_stage: int = _saved("int", 0)               # mould: growth stage (0.._GROW_STAGES)
    t_stage_end: float = _saved("float", 0.0)        # mould: the stage or the settling ends
    t_free: float | None = _saved("optional")        # the walls and the floor switched off
    t_rest_since: float | None = _saved("optional")  # the pieces at rest since
    rest_p95_speed: float | None = _saved("optional")   # m/s, P95 speed at the last check
    t_bonds: float | None = _saved("optional")       # the freeze bonds formed
    #: "reversal" once the run has ended, the reversal and the free settling done (not saved:
    #: a checkpoint is never written after that); None while running
    terminated_by: str | None = None


_ENCODE = {
    "str": np.array, "array": lambda v: v, "int": np.int64, "float": np.float64,
    "bool": np.bool_, "optional": lambda v: np.float64(np.nan if v is None else v),
    "optional_str": lambda v: np.array(v or ""),
    "json": lambda v: np.array(json.dumps(json_clean(v))),
}
_DECODE = {
    "str": str, "array": lambda v: np.array(v, dtype=float), "int": int, "float": float,
    "bool": bool, "optional": lambda v: None if math.isnan(float(v)) else float(v),
    "optional_str": lambda v: str(v) or None, "json": lambda v: json.loads(str(v)),
}


# --------------------------------------------------------------------------------------------
# init_fn / apply_fn
# --------------------------------------------------------------------------------------------
def creation_init(scene: Scene, *, seed: int | None = None, orientation: str = "aligned",
                  max_time: float | None = None, n_particles: int | None = None,
                  allow_large: bool = False, log=None) -> tuple[Creation, CreationState]:
    """The creation of ``scene`` ready to run: rubble on the grid, the engine with its planes
    (the auxiliary planes and the keel floor inactive), and the initial state (float-up).
    Arguments as :func:`dem_core.ridge.builder.build_ridge`; the limits of
    :mod:`dem_core.engine.limits` are checked before anything large is allocated."""
    from dem_core.engine.limits import check_pieces, check_steps
    from dem_core.engine.overlap import make_overlap_scratch

    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    seed = scene.seed if seed is None else seed
    c = scene.creation
    r = scene.ridge
    max_time = c.max_time if max_time is None else float(max_time)
    if not (math.isfinite(max_time) and max_time > 0):
        raise ValueError(f"max_time: must be > 0 s, got {max_time!r}")
    if n_particles is not None and int(n_particles) < 1:
        raise ValueError(f"n_particles: must be >= 1, got {n_particles}")
    if n_particles is not None:
        check_pieces(n_particles, "n_particles", allow_large=allow_large)
    else:
        check_pieces(estimated_piece_count(scene), "ridge: the keel profile and void fraction",
                     allow_large=allow_large)
    rubble = creation_rubble(scene, seed, n_particles)
    start_scale = None
    if c.method == "mould":
        walls = mould_scene(scene)       # the mould's profile (the edge allowance)
        positions, quats, start_scale, grid = mould_placement(rubble, walls,
                                                              orientation=orientation, seed=seed)
        effects = _grow_effects(scene)
        world, planes = _creation_world(walls, _scaled_rubble(rubble, start_scale), positions,
                                        quats, mould=True)
    else:
        positions, quats, grid = grid_placement(rubble, scene, orientation=orientation,
                                                seed=seed)
        effects = dem_effects(scene)
        world, planes = _creation_world(scene, rubble, positions, quats, mould=False)
    sim = scene_simulation(scene, world, effects=effects)
    dt = sim.dt
    check_steps(max_time, dt, "creation.max_time", allow_large=allow_large)
    warn_sliver(sim, log)

    # float-up cap from the terminal rise speed of a flat piece rising face first, with the
    # engine's drag area = surface / 4 ~ face area / 2: Δρ g t A = ½ ρ_w C_d (A/2) v² (assumed)
    rho_w = scene.water.density
    c_d = max(r.viscous_damping_coefficient, 1e-3)
    thickness = r.rubble_thickness
    rise_speed = math.sqrt(2.0 * (rho_w - r.ice_density) * scene.scene.gravity * thickness
                           / (rho_w * c_d * 0.5))
    float_cap = min(max_time, 4.0 * grid.get("grid_depth", 0.0) / rise_speed + 1.0)

    creation = Creation(
        scene=scene, seed=seed, orientation=orientation, n_particles=n_particles, rubble=rubble,
        world=world, sim=sim, planes=planes, grid=grid, dt=dt, max_time=max_time,
        float_cap=float_cap, rest_speed=_REST_SPEED_FRACTION * rise_speed,
        force_limit=_plane_force_limit(scene, float(np.sum(rubble.volume))),
        guard_limit=sim.params.max_overlap_fraction,
        body_friction=world.friction.copy(), plane_friction=world.plane_friction.copy(),
        clip_scratch=make_overlap_scratch(world.geometry)[0],
        overlap_scratch=np.zeros(world.n_bodies), log=log, method=c.method,
        start_scale=start_scale,
        stage_scale=0.0 if c.method == "mould" else 1.0, stage_effects=tuple(effects))
    if c.method == "mould":
        state = CreationState(phase="grow", grow_stage=0, t_stage_end=_GROW_STAGE_TIME)
        if log:
            log(f"mould: {len(rubble.volume)} pieces in {grid['cells']} cells of "
                f"{grid['cell'][0]:.4g} x {grid['cell'][1]:.4g} x {grid['cell'][2]:.4g} m, "
                f"start scale {grid['mean_scale']:.3f} (mean), "
                f"solid fraction {grid['start_solid_fraction']:.3f}")
        return creation, state
    return creation, CreationState()


def _creation_world(scene: Scene, rubble, positions, orientations, *, mould: bool):
    """The creation's world: the rubble, the level ice and end walls, the two auxiliary planes
    and the keel floor (planes: inactive, placed after the float-up; mould: active, at the
    profile's side lines and bottom). Returns (world, planes)."""
    r = scene.ridge
    builder, planes = rubble_world_builder(scene, rubble, positions, orientations)
    n_left, n_right = side_normals(scene)
    half = 0.5 * r.width_waterline if mould else 10 * r.width_waterline
    # friction: docstring, 3.
    aux_mu = aux_plane_friction(scene)
    planes["aux_left"] = builder.add_plane(n_left, (r.center_x - half, 0, 0),
                                           young_modulus=r.young_modulus, friction=aux_mu,
                                           active=mould)
    planes["aux_right"] = builder.add_plane(n_right, (r.center_x + half, 0, 0),
                                            young_modulus=r.young_modulus, friction=aux_mu,
                                            active=mould)
    # keel floor (creation-only, assumed): the solid half-space below the keel bottom while the
    # planes compact (docstring, 5.) or the pieces grow
    planes["keel_floor"] = builder.add_plane((0, 0, 1), (r.center_x, 0, -r.keel_height),
                                             young_modulus=r.young_modulus,
                                             friction=r.friction_coefficient, active=mould)
    return builder.build(), planes


def _grow_effects(scene: Scene) -> tuple:
    """The engine's effects while the mould's pieces grow: the scene's without gravity and
    buoyancy (module docstring, "Method mould")."""
    return tuple(e for e in dem_effects(scene) if e not in _GROW_OFF)


def _scaled_rubble(rubble, scale):
    """``rubble`` with piece i scaled by scale[i] about its centroid (volumes s^3, areas s^2,
    inertia s^5)."""
    import dataclasses
    scale = np.asarray(scale, dtype=float)
    per_vertex = np.repeat(scale, np.diff(rubble.vert_offset))
    return dataclasses.replace(
        rubble, flat_vertices=rubble.flat_vertices * per_vertex[:, None],
        aabb=rubble.aabb * scale[:, None], volume=rubble.volume * scale ** 3,
        area=rubble.area * scale ** 2, inertia=rubble.inertia * (scale ** 5)[:, None, None])


def _mould_stage(creation: Creation, fraction: float, effects: tuple) -> None:
    """Rebuild the world with the pieces at growth ``fraction`` (0: the start scales, 1: full
    size) and the engine with ``effects``, continuing from the current state (time, step count,
    contacts' springs; the forces are evaluated afresh on the new shapes)."""
    old = creation.sim
    state = old.save_state()
    state["forces_valid"] = np.bool_(False)
    s0 = creation.start_scale
    scale = np.minimum(s0 + (1.0 - s0) * fraction, 1.0)
    world, _ = _creation_world(mould_scene(creation.scene),
                               _scaled_rubble(creation.rubble, scale),
                               old.world.position, old.world.quaternion, mould=True)
    sim = scene_simulation(creation.scene, world, effects=effects)
    sim.restore_state(state)
    sim.set_friction(body_friction=old.world.friction, plane_friction=old.world.plane_friction)
    creation.world, creation.sim = world, sim
    creation.stage_scale, creation.stage_effects = float(fraction), tuple(effects)


def mould_planned_end(scene: Scene) -> float:
    """Simulated time (s) at which a mould creation ends."""
    return ((_GROW_STAGES + 1) * _GROW_STAGE_TIME + _GROW_RELAX_TIME + _SETTLE_TIME
            + scene.creation.reversal_duration + _FREE_TYPICAL_TIME)


def creation_done(creation: Creation, state: CreationState) -> bool:
    """True once the run has ended: at rest after the reversal, or at max_time."""
    return (state.terminated_by is not None
            or not creation.sim.time < creation.max_time - 0.5 * creation.sim.dt)


def creation_step(creation: Creation, state: CreationState, *, step_cap: int = 0,
                  observe=None) -> CreationState:
    """One check interval: step the engine up to the next phase check (at most ``step_cap``
    steps when > 0), call ``observe(state)`` (frames, progress), then run the current phase's
    check, which may move, activate or reverse the planes, change the friction and the phase.
    The engine is stepped in place; ``state`` is updated and returned."""
    n_steps = _steps_to_next_check(creation, state)
    if step_cap > 0:
        n_steps = min(n_steps, step_cap)
    creation.sim.step(n_steps)
    if observe is not None:
        observe(state)
    if state.phase in ("grow", "settle"):
        _check_mould(creation, state)
    elif state.phase == "float_up":
        _check_float_up(creation, state)
    elif state.phase == "compaction":
        _check_compaction(creation, state)
    elif state.phase == "fill":
        _check_fill(creation, state)
    elif state.phase == "reversed":
        if creation.sim.time >= (state.t_reverse + creation.scene.creation.reversal_duration
                                 - 0.5 * creation.sim.dt):
            _free(creation, state)
    elif state.phase == "free":
        _check_free(creation, state)
    return state


def _free(creation: Creation, state: CreationState) -> None:
    """Switch the creation's own walls off (the auxiliary planes or the mould's side walls and
    the keel floor): from here on the world is the one a structure run starts in."""
    sim = creation.sim
    if sim.bonds is not None and state.t_bonds is None:
        _freeze(creation, state)
    for plane in (creation.left, creation.right, creation.floor):
        sim.set_plane(plane, velocity=(0.0, 0.0, 0.0), active=False)
    state.phase, state.t_free, state.t_rest_since = "free", sim.time, None
    if creation.log:
        creation.log(f"t = {sim.time:.3f} s: the creation's walls off; settling freely until "
                     f"at rest (P95 speed < {1e3 * creation.rest_speed:.3g} mm/s, "
                     f"{_FREE_MAX_TIME:g} s at most)")


def _freeze(creation: Creation, state: CreationState) -> None:
    """Freeze a bond at every rubble-rubble contact now (module docstring, "Freeze bonds")."""
    sim = creation.sim
    formed = sim.form_bonds()
    state.t_bonds = sim.time
    if creation.log:
        creation.log(f"t = {sim.time:.3f} s: {formed} freeze bonds formed")


def _at_rest(state: CreationState, time: float, dt: float) -> bool:
    """Whether the free settling has reached rest by ``time`` s: below the rest speed for
    _REST_HOLD_TIME and settling for _FREE_MIN_TIME (half a step's slack, dt s)."""
    return (state.t_free is not None and state.t_rest_since is not None
            and time - state.t_rest_since >= _REST_HOLD_TIME - 0.5 * dt
            and time - state.t_free >= _FREE_MIN_TIME - 0.5 * dt)


def _check_free(creation: Creation, state: CreationState) -> None:
    """End the free settling once the pieces have been at rest for _REST_HOLD_TIME (and it has
    lasted _FREE_MIN_TIME), or after _FREE_MAX_TIME (module docstring, "Free settling")."""
    sim = creation.sim
    speed = np.linalg.norm(creation.world.velocity[creation.world.is_rubble], axis=1)
    state.rest_p95_speed = float(np.percentile(speed, 95.0)) if speed.size else 0.0
    if state.rest_p95_speed < creation.rest_speed:
        if state.t_rest_since is None:
            state.t_rest_since = sim.time
    else:
        state.t_rest_since = None
    elapsed = sim.time - state.t_free
    at_rest = _at_rest(state, sim.time, sim.dt)
    if at_rest or elapsed >= _FREE_MAX_TIME - 0.5 * sim.dt:
        state.terminated_by = "reversal"
        if creation.log:
            what = "at rest" if at_rest else "NOT at rest (the free settling's cap)"
            creation.log(f"t = {sim.time:.3f} s: {what} after {elapsed:.2f} s free, P95 speed "
                         f"{1e3 * state.rest_p95_speed:.3g} mm/s")


def _steps_to_next_check(creation: Creation, state: CreationState) -> int:
    sim, c = creation.sim, creation.scene.creation
    dt = sim.dt
    n_steps = min(_CHECK_STEPS, max(1, int(round((creation.max_time - sim.time) / dt))))
    if state.phase in ("grow", "settle"):
        n_steps = min(n_steps, max(1, int(round((state.t_stage_end - sim.time) / dt))))
    elif state.phase == "fill":
        n_steps = min(n_steps, max(1, int(round(0.25 * _FILL_PATIENCE / dt))))
    elif state.phase == "compaction":
        # step exactly to the reversal point (the distance closes at most at 2 plane_speed)
        remaining = (creation.waterline_distance() - creation.scene.ridge.width_waterline) / (
            max(float(np.sum(state.speed_factor)), 0.0) * c.plane_speed * dt + 1e-300)
        n_steps = min(n_steps, _COMPACTION_CHECK_STEPS,
                      max(1, int(math.ceil(remaining - 1e-9))))
    elif state.phase == "reversed":
        left_steps = int(round((state.t_reverse + c.reversal_duration - sim.time) / dt))
        n_steps = min(n_steps, max(1, left_steps))
    return n_steps


def _check_mould(creation: Creation, state: CreationState) -> None:
    """Method mould: at the end of each growth stage the next one (the pieces a step larger),
    after the last the buoyancy on (phase "settle"), and after the settling the walls withdraw
    (the reversal)."""
    sim = creation.sim
    if sim.time < state.t_stage_end - 0.5 * sim.dt:
        return
    if state.phase == "grow" and state.grow_stage < _GROW_STAGES:
        state.grow_stage += 1
        _mould_stage(creation, state.grow_stage / _GROW_STAGES, creation.stage_effects)
        extra = _GROW_RELAX_TIME if state.grow_stage == _GROW_STAGES else 0.0
        state.t_stage_end = sim.time + _GROW_STAGE_TIME + extra
    elif state.phase == "grow":
        _mould_stage(creation, 1.0, dem_effects(creation.scene))
        if creation.sim.bonds is not None:
            _freeze(creation, state)
        state.phase, state.t_stage_end = "settle", sim.time + _SETTLE_TIME
        state.profile_at_reversal = None
        if creation.log:
            creation.log(f"t = {sim.time:.3f} s: the pieces at full size in the mould; "
                         f"buoyancy on (keel {keel_depth_p95(creation.world, creation.scene, creation.grid['d_max']):.3f} m deep)")
    else:
        _reverse(creation, state, "mould", creation.waterline_distance())


def _check_float_up(creation: Creation, state: CreationState) -> None:
    """End the float-up once the rubble has settled (or at the cap): planes and floor placed."""
    sim, world, scene = creation.sim, creation.world, creation.scene
    c, r, floor, d_max = scene.creation, scene.ridge, creation.floor, creation.grid["d_max"]
    # 95th percentile: a few pieces rattling at the surface do not hold up the run
    v_max = float(np.percentile(np.linalg.norm(world.velocity, axis=1), 95.0))
    settled = v_max < 0.5 * c.plane_speed and sim.time > 10 * _CHECK_STEPS * creation.dt
    if not (settled or sim.time >= creation.float_cap):
        return
    _activate_aux_planes(sim, world, scene, creation.left, creation.right, d_max)
    # the floor starts clear of the rubble and rises to the keel bottom if needed
    z_low = float(np.min(world_vertices(world)[:, 2]))
    sim.set_plane(floor, offset=min(-r.keel_height, z_low - _PLANE_GAP_FRACTION * d_max),
                  active=True)
    state.floor_rising = bool(world.plane_offset[floor] < -r.keel_height)
    if state.floor_rising:
        sim.set_plane(floor, velocity=(0.0, 0.0, c.plane_speed))
    state.phase, state.t_float_end = "compaction", sim.time
    state.start_distance = creation.waterline_distance()
    state.friction_fraction = 1.0
    state.t_check = sim.time
    if creation.log:
        creation.log(f"t = {sim.time:.3f} s: float-up over (95 % of speeds < {v_max:.3g} m/s); "
                     f"auxiliary planes {state.start_distance:.3f} m apart at the waterline")


def _check_compaction(creation: Creation, state: CreationState) -> None:
    """Force-limited plane motion: each plane slows down smoothly as the rubble's push on it
    approaches the limit, and stops while a piece is crushed into it; the floor; the friction
    easing; the reversal at the width or on a stall (docstring, steps 5 and 6)."""
    sim, world, scene = creation.sim, creation.world, creation.scene
    c, r, floor = scene.creation, scene.ridge, creation.floor
    check_time = sim.time - state.t_check
    state.t_check = sim.time
    new_factor, crush_held = _plane_speed_factors(creation, state)
    if not np.array_equal(new_factor, state.speed_factor):
        state.speed_factor = new_factor
        creation.set_plane_speeds(state.speed_factor)
    if state.floor_rising and world.plane_offset[floor] >= -r.keel_height:
        sim.set_plane(floor, offset=-r.keel_height, velocity=(0.0, 0.0, 0.0))
        state.floor_rising = False
    elif state.floor_rising and crush_held != bool(world.plane_velocity[floor, 2] == 0.0):
        sim.set_plane(floor, velocity=(0.0, 0.0, 0.0 if crush_held else c.plane_speed))
    distance = creation.waterline_distance()
    # friction eases off only while the rubble holds both planes back (creation-only
    # device), so the packing keeps as much of its friction as still lets the planes
    # advance; it is the scene value again from the reversal on
    if np.mean(state.speed_factor) < 0.5:
        state.friction_fraction = max(c.friction_floor, state.friction_fraction
                                      * math.exp(-check_time / _FRICTION_EASE_TIME))
        creation.set_friction(state.friction_fraction)
        state.min_friction_fraction = min(state.min_friction_fraction, state.friction_fraction)
    if np.all(np.abs(state.speed_factor) < _STALL_SPEED_FACTOR):
        if state.t_stalled is None:
            state.t_stalled = sim.time
            state.stall_count += 1
    else:
        state.t_stalled = None
    at_width = distance <= r.width_waterline + 1e-9
    stalled = state.t_stalled is not None and sim.time - state.t_stalled >= _STALL_TIME
    if at_width:
        _start_fill(creation, state, distance)
    elif stalled:
        _reverse(creation, state, "stall", distance)


def _start_fill(creation: Creation, state: CreationState, distance: float) -> None:
    """The planes stop at the width and hold there (a mould of the profile) while the rubble
    settles into the keel (docstring, step 6)."""
    state.speed_factor = np.zeros(2)
    creation.set_plane_speeds(state.speed_factor)
    state.phase, state.t_fill = "fill", creation.sim.time
    state.fill_best_depth = keel_depth_p95(creation.world, creation.scene,
                                                creation.grid["d_max"])
    state.t_fill_deepened = creation.sim.time
    if creation.log:
        creation.log(f"t = {creation.sim.time:.3f} s: planes at the width ({distance:.3f} m "
                     f"apart at the waterline), holding; keel {state.fill_best_depth:.3f} m "
                     f"deep (target {creation.scene.ridge.keel_height:.3f} m)")


def _check_fill(creation: Creation, state: CreationState) -> None:
    """End the hold once the keel reaches the target depth, stops deepening or the hold's cap
    is reached (docstring, step 6); then reverse."""
    sim, scene = creation.sim, creation.scene
    r = scene.ridge
    depth = keel_depth_p95(creation.world, scene, creation.grid["d_max"])
    if depth > state.fill_best_depth + _FILL_DEEPENING * r.rubble_thickness:
        state.fill_best_depth, state.t_fill_deepened = depth, sim.time
    reached = depth >= _FILL_DEPTH_REACHED * r.keel_height
    still = sim.time - state.t_fill_deepened >= _FILL_PATIENCE
    if reached or still or sim.time - state.t_fill >= _FILL_MAX_TIME:
        _reverse(creation, state, "width", creation.waterline_distance())


def _plane_speed_factors(creation: Creation, state: CreationState):
    """The planes' new speed factors (steps of 1/20; 0 while a piece is crushed into a plane,
    negative to back off near the guard) and whether the crush hold acts; updates the
    largest reaction and overlap seen."""
    sim, world = creation.sim, creation.world
    left, right, poly = creation.left, creation.right, creation.clip_scratch
    reaction = -np.einsum("ij,ij->i", sim.plane_reactions()[[left, right]],
                          world.plane_normal[[left, right]])
    state.max_reaction = max(state.max_reaction, float(reaction.max()))
    crushed = np.array([_plane_overlap_fraction(sim, world, q, poly) for q in (left, right)])
    new_factor = np.clip((1.0 - reaction / creation.force_limit) / (1.0 - _SLOWDOWN_START),
                         0.0, 1.0)
    # in steps of 1/20: set_plane makes the engine re-evaluate the forces at the same
    # state (one force evaluation more), so only on a real change
    new_factor = np.round(new_factor * 20.0) / 20.0
    new_factor[crushed > _HOLD_OVERLAP_FRACTION] = 0.0
    # a piece crushed anywhere (between pieces, against the level ice or an end wall,
    # e.g. a small piece pinned by a large one) holds both planes, and near the guard
    # limit they back off, so the packing relaxes instead of the run stopping
    worst = float(np.max(_total_overlap_fractions(sim, world, poly, creation.overlap_scratch)))
    state.max_total_overlap = max(state.max_total_overlap, worst)
    # only a deepening crush holds the planes: a piece jammed in a corner (end wall and level
    # ice) can sit at a steady overlap the planes do not change (measured: 31 % of its volume
    # for 20 s of the Table 10 slice, the planes held 10 cm short of the width)
    if sim.time - state.t_worst >= _CRUSH_GROWTH_TIME:
        state.crush_growing = worst > state.worst_overlap + _CRUSH_GROWTH
        state.worst_overlap, state.t_worst = worst, sim.time
    retreat = worst > _CRUSH_RETREAT * creation.guard_limit
    crush_held = retreat or (state.crush_growing and worst > _CRUSH_HOLD * creation.guard_limit)
    if crush_held:
        state.crush_hold_count += 1
        new_factor[:] = -_RETREAT_SPEED_FACTOR if retreat else 0.0
    return new_factor, crush_held


def _reverse(creation: Creation, state: CreationState, cause: str, distance: float) -> None:
    """Reverse the planes and the floor, restore the scene's friction, record the profile."""
    sim, c = creation.sim, creation.scene.creation
    state.reversal_cause = cause
    creation.set_friction(1.0)
    factor = reversal_speed(creation.scene) / c.plane_speed
    state.speed_factor = np.full(2, factor)
    creation.set_plane_speeds(state.speed_factor, direction=-1.0)
    # the floor stays: moving away, it let the squeezed pack follow it below the keel
    # (punch_small, seeds 1-3: keel depth +8..+10 %)
    sim.set_plane(creation.floor, velocity=(0.0, 0.0, 0.0))
    state.phase, state.t_reverse = "reversed", sim.time
    state.profile_at_reversal = ridge_profile_statistics(creation.world, creation.scene,
                                                         d_max=creation.grid["d_max"])
    if creation.log and cause == "mould":
        creation.log(f"t = {sim.time:.3f} s: the side walls withdrawing "
                     f"({reversal_speed(creation.scene) * c.reversal_duration:.3g} m in "
                     f"{c.reversal_duration:g} s; {distance:.3f} m apart at the waterline)")
    elif creation.log:
        creation.log(f"t = {sim.time:.3f} s: planes reversing ({cause}: "
                     f"{distance:.3f} m apart at the waterline; largest plane reaction "
                     f"{state.max_reaction:.3g} N of limit {creation.force_limit:.3g} N)")


# --------------------------------------------------------------------------------------------
# Checkpoints and the outcome
# --------------------------------------------------------------------------------------------
def creation_checkpoint(creation: Creation, state: CreationState, wall_time: float) -> dict:
    """The run arrays of a checkpoint (:func:`dem_core.io.checkpoint.save_checkpoint`, with
    ``creation.sim.save_state()``): the saved fields of ``state`` (``wall_time``: s so far, all
    processes) and the friction the creation set. Same entries as before the state dataclass."""
    run = {f.name: _ENCODE[f.metadata["saved"]](getattr(state, f.name))
           for f in fields(state) if "saved" in f.metadata}
    run["wall_time"] = np.float64(wall_time)
    run["body_friction"] = creation.world.friction.copy()
    run["plane_friction"] = creation.world.plane_friction.copy()
    return run


def creation_restore(creation: Creation, sim_state: dict, run: dict) -> CreationState:
    """Put the engine back to a checkpoint's state (with its friction) and return the state;
    a mould creation's world is rebuilt at the checkpoint's growth stage first."""
    # a checkpoint of an earlier version lacks the later fields: their defaults
    state = CreationState(**{f.name: _DECODE[f.metadata["saved"]](run[f.name])
                             for f in fields(CreationState)
                             if "saved" in f.metadata and f.name in run})
    if creation.method == "mould":
        growing = state.phase == "grow"
        _mould_stage(creation, state.grow_stage / _GROW_STAGES if growing else 1.0,
                     _grow_effects(creation.scene) if growing else dem_effects(creation.scene))
    creation.sim.restore_state(sim_state)
    creation.sim.set_friction(body_friction=run["body_friction"],
                              plane_friction=run["plane_friction"])
    return state


def creation_stats(creation: Creation, state: CreationState, wall_time: float) -> dict:
    """The ridge's profile statistics and the run's figures (RidgeBuild.stats); SimulationError
    when a profile figure is not finite."""
    from dem_core.engine.errors import SimulationError
    world, sim, scene, grid = creation.world, creation.sim, creation.scene, creation.grid
    r = scene.ridge
    stats = ridge_profile_statistics(world, scene, d_max=grid["d_max"])
    for key in PROFILE_KEYS:
        if not math.isfinite(stats[key]):
            raise SimulationError(-1, sim.time, "non-finite ridge statistics",
                                  f"{key} = {stats[key]} after the creation: the rubble "
                                  "left the profile (check the scene's magnitudes)")
    profile_at_reversal = state.profile_at_reversal
    stats.update(
        n_particles=len(creation.rubble.volume), seed=creation.seed,
        orientation=creation.orientation, d_max=grid["d_max"],
        method=creation.method, grid_cell=grid["cell"], grid_per_row=grid.get("per_row"),
        grid_rows=grid.get("rows"), grid_layers=grid["layers"],
        grid_depth=grid.get("grid_depth"), mould_start_scale=grid.get("mean_scale"),
        mould_turned_pieces=grid.get("turned"),
        mould_start_solid_fraction=grid.get("start_solid_fraction"), dt=creation.sim.dt,
        simulated_time=sim.time, steps=sim.step_count, float_up_end_time=state.t_float_end,
        reversal_time=state.t_reverse, terminated_by=state.terminated_by or "max_time",
        free_settle_start=state.t_free,
        free_settle_time=None if state.t_free is None else sim.time - state.t_free,
        at_rest=_at_rest(state, sim.time, sim.dt),
        rest_speed=creation.rest_speed, final_p95_speed=state.rest_p95_speed,
        freeze_bonds_formed=sum(sim.bond_counts) if sim.bonds is not None else None,
        freeze_bonds_time=state.t_bonds,
        freeze_bonds_intact=sim.bond_counts[0] if sim.bonds is not None else None,
        freeze_bond_strength=r.freeze_bond_strength if sim.bonds is not None else None,
        plane_stall_count=state.stall_count, reversal_cause=state.reversal_cause,
        plane_force_limit=creation.force_limit, max_plane_reaction=state.max_reaction,
        max_compaction_overlap_fraction=state.max_total_overlap,
        crush_hold_checks=state.crush_hold_count,
        min_compaction_friction=state.min_friction_fraction * r.friction_coefficient,
        profile_at_reversal=({k: profile_at_reversal[k] for k in PROFILE_KEYS}
                             if profile_at_reversal is not None else None),
        final_plane_distance_waterline=(creation.waterline_distance()
                                        if state.t_float_end is not None
                                        or creation.method == "mould" else None),
        wall_time=wall_time,
        target_keel_depth=r.keel_height, target_width_waterline=r.width_waterline,
        target_width_ice_underside=2.0 * r.half_width_at(
            r.level_ice_underside(scene.water.density)),
        target_keel_width=r.keel_width, target_porosity=r.void_fraction)
    return stats


# --------------------------------------------------------------------------------------------
# Plane control and progress
# --------------------------------------------------------------------------------------------
def _report_expected_end(progress, phase, time, t_reverse, reversal_duration, distance, width,
                         full_closing_speed, closing_seen, t_stalled=None, t_fill=None):
    """Tell the progress bar when the creation should end: the reversal_duration and a typical
    free settling (_FREE_TYPICAL_TIME) after the planes reach the width, at the closing speed
    (m/s) seen so far in this process (the nominal full speed until there is one, a bound: held
    planes close slower); while both planes are stalled (since t_stalled s) no later than the
    stall reversal, _STALL_TIME after the stall began; while holding at the width (since t_fill
    s), the hold's cap; while settling freely, the typical time or a moment ahead of now, never
    past the settling's cap; unknown while floating up. Returns the updated closing_seen
    reference (t s, m)."""
    if phase in ("reversed", "free"):   # the free settling begins reversal_duration later
        t_free = t_reverse + reversal_duration
        progress.expect_end(min(max(t_free + _FREE_TYPICAL_TIME, time + _REST_HOLD_TIME),
                                t_free + _FREE_MAX_TIME))
    elif phase == "fill":         # the hold's cap bounds it (its checks may end it sooner)
        progress.expect_end(t_fill + _FILL_MAX_TIME + reversal_duration + _FREE_TYPICAL_TIME)
    elif phase == "compaction":
        if closing_seen is None:
            closing_seen = (time, distance)
        elapsed = time - closing_seen[0]
        speed = (closing_seen[1] - distance) / elapsed if elapsed > 0 else 0.0
        if not speed > 0.0:
            speed = full_closing_speed
        end = time + max(distance - width, 0.0) / speed + reversal_duration + _FREE_TYPICAL_TIME
        if t_stalled is not None:
            end = min(end, t_stalled + _STALL_TIME + reversal_duration + _FREE_TYPICAL_TIME)
        progress.expect_end(end)
    return closing_seen


def reversal_speed(scene: Scene) -> float:
    """Speed (m/s) of the reversed planes: plane_speed, but no more than one rubble thickness
    (method mould: a quarter of it) over the reversal_duration (docstring, step 6 and
    "Method mould")."""
    c = scene.creation
    distance = scene.ridge.rubble_thickness * (_MOULD_REVERSAL_FRACTION if c.method == "mould"
                                               else 1.0)
    return min(c.plane_speed, distance / c.reversal_duration)


def aux_plane_friction(scene: Scene) -> float:
    """The auxiliary planes' friction coefficient (-): max(mu, s), the least for which a piece
    sliding down a plane moving inward gets no lift (docstring, step 3)."""
    r = scene.ridge
    return max(r.friction_coefficient, side_slope(r))


def _plane_force_limit(scene: Scene, solid_volume: float) -> float:
    """Largest push, N, an auxiliary plane exerts (module docstring, step 5)."""
    r = scene.ridge
    return (_FORCE_LIMIT_FACTOR * (1.0 + aux_plane_friction(scene))
            * (scene.water.density - r.ice_density) * scene.scene.gravity * solid_volume)


@nb.njit(cache=True)
def _total_overlap_kernel(pairs, planes, position, bounding_radius, volume, polyhedra, poly, out):
    """out[b] = (overlap volume of body b with all other bodies and active planes) / its
    volume: the quantity the engine's deep-overlap guard checks (forces.guard_kernel).
    pairs = (pair_a, pair_b, pair_volume m^3), planes = (normal, offset m, active), polyhedra
    the world-frame :class:`dem_core.engine.forces.Polyhedra`."""
    pair_a, pair_b, pair_volume = pairs
    plane_normal, plane_offset, plane_active = planes
    vertices, face_normal, face_d, face_offset, loop_offset, loop_vertex, vert_offset = polyhedra
    n = out.shape[0]
    for b in range(n):
        out[b] = 0.0
    for m in range(pair_a.shape[0]):
        out[pair_a[m]] += pair_volume[m]
        out[pair_b[m]] += pair_volume[m]
    for b in range(n):
        for q in range(plane_normal.shape[0]):
            if not plane_active[q]:
                continue
            height = (plane_normal[q, 0] * position[b, 0] + plane_normal[q, 1] * position[b, 1]
                      + plane_normal[q, 2] * position[b, 2] - plane_offset[q])
            if height < bounding_radius[b]:
                out[b] += halfspace_clip_kernel(b, plane_normal[q], plane_offset[q], vertices,
                                                face_normal, face_d, face_offset, loop_offset,
                                                loop_vertex, vert_offset, poly)[0]
        out[b] /= volume[b]


def _total_overlap_fractions(sim, world: World, poly, out) -> np.ndarray:
    """Each body's total overlap / its volume at the last step (see _total_overlap_kernel)."""
    from dem_core.engine.forces import Polyhedra
    g = world.geometry
    _total_overlap_kernel((sim.pair_a, sim.pair_b, sim.pair_volume),
                          (world.plane_normal, world.plane_offset, world.plane_active),
                          world.position, g.bounding_radius, world.volume,
                          Polyhedra(sim.world_vertices, sim.world_face_normal, sim.world_face_d,
                                    g.face_offset, g.loop_offset, g.loop_vertex, g.vert_offset),
                          poly, out)
    return out


def _plane_overlap_fraction(sim, world: World, plane: int, poly) -> float:
    """Largest overlap volume / body volume of any body with ``plane`` (exact clip of the
    world-frame polyhedra, dem_core.engine.overlap.halfspace_clip_kernel), at the last step."""
    g = world.geometry
    n = world.plane_normal[plane]
    d = world.plane_offset[plane]
    near = np.flatnonzero(world.position @ n - d < g.bounding_radius)
    if near.size == 0:
        return 0.0
    worst = 0.0
    for body in near:
        vol = halfspace_clip_kernel(int(body), n, float(d), sim.world_vertices,
                                    sim.world_face_normal, sim.world_face_d, g.face_offset,
                                    g.loop_offset, g.loop_vertex, g.vert_offset, poly)[0]
        worst = max(worst, vol / world.volume[body])
    return worst


def _activate_aux_planes(sim, world, scene, left, right, d_max):
    """Place both auxiliary planes just clear of the rubble, symmetric about the ridge's
    center_x (so the keel forms there, wherever the rubble drifted), and start them moving
    inward."""
    c, centre = scene.creation, scene.ridge.center_x
    gap = _PLANE_GAP_FRACTION * d_max
    verts = world_vertices(world)
    # the half-distance of the waterline traces that puts every vertex on both free sides
    half = 0.0
    for plane in (left, right):
        normal = world.plane_normal[plane]
        offset = float(np.min(verts @ normal)) - gap
        half = max(half, abs(offset / normal[0] - centre))
    for plane, sign in ((left, 1.0), (right, -1.0)):
        normal = world.plane_normal[plane]
        sim.set_plane(plane, offset=normal[0] * (centre - sign * half),
                      velocity=(sign * c.plane_speed, 0.0, 0.0), active=True)
