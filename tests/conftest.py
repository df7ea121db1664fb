"""Test-session settings and the fixtures the test folders share.

Caches go to a temporary folder (removed afterwards), never the home. The suite's markers are
given by module in one table (``MODULE_MARKERS``, keyed by the module's path under tests/) and by
test for the slow ones (``SLOW_TESTS``, the tests over 10 s in the CI durations report, keyed
``path::function``), so that e.g. ``python -m pytest -m "not slow and not chost"`` runs the
quick part; tests/project/test_markers.py checks that every name in the tables exists.

Session fixtures, each built once for the whole run and only read by the tests that take them
(a test that edits, damages or deletes its file builds its own): the tiny punch scene's file and
its ridge (``tiny_punch_scene_file``, ``tiny_punch_ridge_file``), the shipped ship_small
scene's co-simulation FMUs (``ship_small_fmus``) and the ship components' plain FMUs
(``ship_component_fmus``). The files built are made read-only, so a test that tried to
write one fails instead of changing it for the tests after it. Paths of the shipped scenes
and ridges, needed at import time, are in tests/support/shipped.py."""
import os
import shutil
import tempfile
from pathlib import Path

import pytest

import models.ship_scene  # noqa: F401 (the [ship] sections, registered with dem_core.config.scene)
from tests.support.scene_blocks import CLI_TINY_SCENE
from tests.support.shipped import SHIP_SMALL_RIDGE, SHIP_SMALL_SCENE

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
        path = item.path.resolve()
        if not path.is_relative_to(TESTS_DIR):
            continue        # a file outside tests/ named on the command line: no table names it
        module = path.relative_to(TESTS_DIR).as_posix()
        for name in MODULE_MARKERS.get(module, ()):
            item.add_marker(getattr(pytest.mark, name))
        if f"{module}::{item.originalname}" in slow:
            item.add_marker(pytest.mark.slow)


def _read_only(paths):
    for path in paths:
        path.chmod(0o444)
    return paths


@pytest.fixture(scope="session")
def tiny_punch_scene_file(tmp_path_factory) -> Path:
    """The tiny punch scene (tests.support.scene_blocks.CLI_TINY_SCENE: ~15 box pieces, a 0.6 s
    creation, a fast 6 cm punch) as a file, ``tiny.toml`` in a folder of its own."""
    path = tmp_path_factory.mktemp("tiny_punch") / "tiny.toml"
    path.write_text(CLI_TINY_SCENE)
    return path


@pytest.fixture(scope="session")
def tiny_punch_ridge_file(tiny_punch_scene_file, tmp_path_factory) -> Path:
    """The tiny punch scene's ridge, built once by ``ridge build`` (the creation stops at its
    max_time, short of the target profile: --allow-short), ``ridge.npz`` alone in its folder."""
    from ridge_cli import main as cli
    out = tmp_path_factory.mktemp("tiny_punch_ridge") / "ridge.npz"
    assert cli.main(["build", str(tiny_punch_scene_file), "-o", str(out), "-q",
                     "--allow-short"]) == 0
    _read_only([out])
    return out


@pytest.fixture(scope="session")
def ship_small_fmus(tmp_path_factory) -> dict:
    """scenes/ship_small.toml's co-simulation FMUs with its shipped ridge, for the default
    Gauss-Seidel coupling: {instance: FMU path} (ridge_cosim.ship_run.build_ship_fmus, ~7 s a
    build). The ridge FMU is the one ``build_ridge_fmu(ship_small.toml, ship_small.npz)``
    writes (motion hermite; the same files, the build time in modelDescription.xml aside)."""
    from dem_core.config.scene import load_scene
    from ridge_cosim.ship_run import build_ship_fmus
    paths = build_ship_fmus(load_scene(SHIP_SMALL_SCENE), SHIP_SMALL_RIDGE,
                            tmp_path_factory.mktemp("ship_small_fmus"))
    _read_only(paths.values())
    return paths


@pytest.fixture(scope="session")
def ship_component_fmus(tmp_path_factory) -> dict:
    """The ship components' FMUs (models.fmu_catalog.SHIP_COMPONENTS) as the plain build
    writes them, no scene's start values (~10 s for the seven): {model identifier: FMU path},
    all in one folder."""
    from models.fmu_adapter import build_fmu, fmu_names
    from models.fmu_catalog import SHIP_COMPONENTS
    out = tmp_path_factory.mktemp("ship_component_fmus")
    paths = {fmu_names(path).model_identifier: build_fmu(path, out) for path in SHIP_COMPONENTS}
    _read_only(paths.values())
    return paths


def pytest_sessionfinish(session, exitstatus):
    if _CACHE_DIR is not None:
        shutil.rmtree(_CACHE_DIR, ignore_errors=True)
