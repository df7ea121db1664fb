"""Test-session settings: caches go to a temporary folder (removed afterwards), never the home;
the suite's markers, given by module in one table (``MODULE_MARKERS``, keyed by the module's path
under tests/) and by test for the slow ones (``SLOW_TESTS``, the tests over 10 s in the CI
durations report, keyed ``path::function``), so that e.g. ``python -m pytest -m "not slow and
not chost"`` runs the quick part. tests/project/test_markers.py checks that every name in the
tables exists."""
import os
import shutil
import tempfile
from pathlib import Path

import pytest

import models.ship_scene  # noqa: F401 (the [ship] sections, registered with dem_core.config.scene)

_CACHE_DIR = None
if "RIDGE_CACHE_DIR" not in os.environ:
    _CACHE_DIR = tempfile.mkdtemp(prefix="ridge-test-cache-")
    os.environ["RIDGE_CACHE_DIR"] = _CACHE_DIR

#: this folder: the tables' paths are relative to it
TESTS_DIR = Path(__file__).resolve().parent

#: marker -> what a test so marked needs or does
MARKERS = {
    "slow": "over 10 s in the CI durations report (a ridge build, a dense pack, a ship run)",
    "fmu": "builds or loads FMUs (pythonfmu, fmpy)",
    "chost": "compiles and runs the plain C FMI host (needs cc and the Python headers)",
    "osp": "co-simulates in libcosim (libcosimpy)",
    "ssp": "writes or runs an SSP (ecos from the test extras)",
    "dask": "runs a Dask sweep",
}

#: test module (path under tests/) -> markers of every test in it (a module is marked when its tests need that)
MODULE_MARKERS = {
    "fmu_ridge/test_ridge_fmu.py": ("fmu", "chost"),
    "models/test_fmu_hosts.py": ("fmu", "chost", "osp", "ssp"),
    "models/test_fmu_portability.py": ("fmu", "chost"),
    "models/test_fmus.py": ("fmu", "osp"),
    "models/test_scene_hydrostatics.py": ("fmu", "osp"),
    "ridge_cli/test_hostile_input.py": ("fmu", "chost", "osp"),
    "ridge_cli/test_limits.py": ("fmu", "osp"),
    "ridge_cosim/test_part_loads.py": ("fmu",),
    "ridge_cosim/test_ship_cosim.py": ("fmu", "osp"),
    "ridge_cosim/test_ssp_hosts.py": ("fmu", "ssp"),
    "ridge_studies/test_sweep.py": ("dask",),
}

#: module path::test function (all its parameter cases) -> slow
SLOW_TESTS = (
    "dem_core/engine/test_benchmark_scenes.py::test_dry_pack_drops_without_crushing_pieces",
    "dem_core/ridge/test_ridge_builder.py::test_friction_floor_bounds_the_easing_and_one_switches_it_off",
    "dem_core/ridge/test_ridge_builder.py::test_interrupted_creation_continues_from_its_checkpoint_bit_for_bit",
    "dem_core/ridge/test_ridge_builder.py::test_mould_reaches_the_table10_slice_profile",
    "ridge_cli/test_cli_build_punch.py::test_punch_frac_and_sleep_speed_options",
    "ridge_cli/test_cli_rubble.py::test_demo_runs_monolithic_and_cosimulated_and_compares",
    "ridge_cli/test_hostile_input.py::test_far_body_is_refused_and_no_kernel_writes_out_of_bounds",
    "ridge_cosim/test_ssp_hosts.py::test_ridge_ship_writes_the_ssp_for_a_jacobi_master_unless_told",
    "ridge_studies/test_study.py::test_ridge_knobs_build_once_share_runs_and_resume",
    "ridge_studies/test_study.py::test_study_of_the_step_knob_converges_resumes_and_recommends",
)


def pytest_configure(config):
    for name, text in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")


def pytest_collection_modifyitems(config, items):
    slow = set(SLOW_TESTS)
    for item in items:
        module = item.path.resolve().relative_to(TESTS_DIR).as_posix()
        for name in MODULE_MARKERS.get(module, ()):
            item.add_marker(getattr(pytest.mark, name))
        if f"{module}::{item.originalname}" in slow:
            item.add_marker(pytest.mark.slow)


def pytest_sessionfinish(session, exitstatus):
    if _CACHE_DIR is not None:
        shutil.rmtree(_CACHE_DIR, ignore_errors=True)
