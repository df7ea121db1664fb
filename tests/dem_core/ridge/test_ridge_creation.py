"""The creation loop's parts (issue 17 §1): init_fn / apply_fn around a state dataclass whose
saved fields are the checkpoint, with the entries checkpoints had before the dataclass (so a
checkpoint written before continues)."""
from __future__ import annotations

import dataclasses

import numpy as np

from dem_core.ridge.creation import (CreationState, creation_checkpoint, creation_done,
                                     creation_init, creation_restore, creation_step)
from dem_core.config.scene import parse_scene
from tests.support.scene_blocks import EFFECTS, SMALL_PUNCH, TINY_RIDGE

try:
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib

SCENE = f"""
[scene]
name = "creation_parts"
kind = "punch"
seed = 3
{EFFECTS}

{TINY_RIDGE}

[creation]
method = "planes"
plane_speed = 0.05
max_time = 1.0

{SMALL_PUNCH}
"""

# the run entries of a ridge-build checkpoint before CreationState (format version 1)
FORMER_RUN_ENTRIES = {
    "phase", "speed_factor", "t_stalled", "stall_count", "max_reaction", "max_total_overlap",
    "crush_hold_count", "reversal_cause", "t_float_end", "t_reverse", "start_distance",
    "min_friction_fraction", "profile_at_reversal", "last_vtk", "floor_rising",
    "friction_fraction", "t_check", "body_friction", "plane_friction", "wall_time"}
# added with the fill hold, the crush hold's growth test, the mould, the free settling and the
# freeze bonds' time; a former checkpoint restores them at their defaults
ADDED_RUN_ENTRIES = {"t_fill", "t_fill_deepened", "fill_best_depth", "worst_overlap", "t_worst",
                     "crush_growing", "grow_stage", "t_stage_end", "t_free", "t_rest_since",
                     "rest_p95_speed", "t_bonds"}


def _creation():
    return creation_init(parse_scene(tomllib.loads(SCENE)), n_particles=12)


def test_checkpoint_entries_are_the_former_ones_and_restore_the_state():
    creation, state = _creation()
    state = dataclasses.replace(state, phase="compaction", speed_factor=np.array([0.25, 0.0]),
                                t_stalled=0.5, stall_count=2, reversal_cause="stall",
                                t_float_end=0.25, profile_at_reversal={"keel_depth": 0.1,
                                                                       "porosity": float("nan")},
                                floor_rising=True, last_vtk=40)
    run = creation_checkpoint(creation, state, wall_time=12.5)
    assert set(run) == FORMER_RUN_ENTRIES | ADDED_RUN_ENTRIES
    former = {k: np.asarray(v) for k, v in run.items() if k in FORMER_RUN_ENTRIES}
    old = creation_restore(creation, creation.sim.save_state(), former)
    assert old.phase == "compaction" and old.t_fill is None and old.worst_overlap == 0.0
    saved = {k: np.asarray(v) for k, v in run.items()}          # as np.load gives them back
    back = creation_restore(creation, creation.sim.save_state(), saved)
    for f in dataclasses.fields(CreationState):
        if f.name in ("speed_factor",):
            np.testing.assert_array_equal(getattr(back, f.name), getattr(state, f.name))
        elif f.name == "profile_at_reversal":
            assert back.profile_at_reversal == {"keel_depth": 0.1, "porosity": None}   # JSON
        elif f.name == "wall_time":
            assert back.wall_time == 12.5
        else:
            assert getattr(back, f.name) == getattr(state, f.name), f.name


def test_step_runs_to_the_time_limit_and_a_state_copy_continues_identically():
    """Stepping the state to the end, or stopping, restoring engine and state and stepping on,
    gives the same bodies."""
    creation, state = _creation()
    for _ in range(3):
        state = creation_step(creation, state)
    mid_sim = creation.sim.save_state()
    mid_run = {k: np.asarray(v) for k, v in creation_checkpoint(creation, state, 0.0).items()}
    while not creation_done(creation, state):
        state = creation_step(creation, state)
    assert creation.sim.time >= creation.max_time - creation.dt and state.terminated_by is None
    end = creation.world.position.copy()
    state = creation_restore(creation, mid_sim, mid_run)
    while not creation_done(creation, state):
        state = creation_step(creation, state)
    np.testing.assert_array_equal(creation.world.position, end)
