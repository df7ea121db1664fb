"""Test-session settings: caches go to a temporary folder (removed afterwards), never the home;
the suite's markers, given by module in one table (``MODULE_MARKERS``) and by test for the slow
ones (``SLOW_TESTS``, the tests over 10 s in the CI durations report), so that e.g.
``python -m pytest -m "not slow and not chost"`` runs the quick part. tests/test_markers.py
checks that every name in the tables exists."""
import os
import shutil
import tempfile

import pytest

import models.ship_scene  # noqa: F401 (the [ship] sections, registered with dem_core.config.scene)

_CACHE_DIR = None
if "RIDGE_CACHE_DIR" not in os.environ:
    _CACHE_DIR = tempfile.mkdtemp(prefix="ridge-test-cache-")
    os.environ["RIDGE_CACHE_DIR"] = _CACHE_DIR

#: marker -> what a test so marked needs or does
MARKERS = {
    "slow": "over 10 s in the CI durations report (a ridge build, a dense pack, a ship run)",
    "fmu": "builds or loads FMUs (pythonfmu, fmpy)",
    "chost": "compiles and runs the plain C FMI host (needs cc and the Python headers)",
    "osp": "co-simulates in libcosim (libcosimpy)",
    "ssp": "writes or runs an SSP (ecos from the test extras)",
    "dask": "runs a Dask sweep",
}

#: test module -> markers of every test in it (a module is marked when its tests need that)
MODULE_MARKERS = {
    "test_fmus": ("fmu", "osp"),
    "test_fmu_hosts": ("fmu", "chost", "osp", "ssp"),
    "test_fmu_portability": ("fmu", "chost"),
    "test_ridge_fmu": ("fmu", "chost"),
    "test_ship_cosim": ("fmu", "osp"),
    "test_ssp_hosts": ("fmu", "ssp"),
    "test_scene_hydrostatics": ("fmu", "osp"),
    "test_part_loads": ("fmu",),
    "test_hostile_input": ("fmu", "chost", "osp"),
    "test_limits": ("fmu", "osp"),
    "test_sweep": ("dask",),
}

#: module::test function (all its parameter cases) -> slow
SLOW_TESTS = (
    "test_benchmark_scenes::test_dry_pack_drops_without_crushing_pieces",
    "test_hostile_input::test_far_body_is_refused_and_no_kernel_writes_out_of_bounds",
    "test_ridge_builder::test_friction_floor_bounds_the_easing_and_one_switches_it_off",
    "test_cli_build_punch::test_punch_frac_and_sleep_speed_options",
    "test_ridge_builder::test_mould_reaches_the_table10_slice_profile",
    "test_ridge_builder::test_interrupted_creation_continues_from_its_checkpoint_bit_for_bit",
    "test_study::test_study_of_the_step_knob_converges_resumes_and_recommends",
    "test_study::test_ridge_knobs_build_once_share_runs_and_resume",
    "test_cli_rubble::test_demo_runs_monolithic_and_cosimulated_and_compares",
    "test_ssp_hosts::test_ridge_ship_writes_the_ssp_for_a_jacobi_master_unless_told",
)


def pytest_configure(config):
    for name, text in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")


def pytest_collection_modifyitems(config, items):
    slow = set(SLOW_TESTS)
    for item in items:
        module = item.module.__name__.rsplit(".", 1)[-1]
        for name in MODULE_MARKERS.get(module, ()):
            item.add_marker(getattr(pytest.mark, name))
        if f"{module}::{item.originalname}" in slow:
            item.add_marker(pytest.mark.slow)


def pytest_sessionfinish(session, exitstatus):
    if _CACHE_DIR is not None:
        shutil.rmtree(_CACHE_DIR, ignore_errors=True)
