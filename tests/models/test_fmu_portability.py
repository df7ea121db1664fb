"""Portable FMUs (issue 32 part 5; the build's interrupt, issue 33).

* The Python environment an FMU needs is declared in ``resources/ridge_fmu_environment.txt``
  and checked at fmi2Instantiate: a missing folder or package fails the instantiation with one
  fmi2Error message saying what is missing and how to point the FMU at an environment.
* numba's cache of an FMU goes to a per-user cache, never into the package it imports.
* The GUID hashes the project code the FMU runs.
* ``embed_code`` (``--embed-code``) makes an FMU that carries the project's code.
* Two Ctrl-C 0.01 s apart during ``ridge fmus`` leave no temporary folder.
"""
from __future__ import annotations

import compileall
import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import textwrap
import time
import zipfile
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from models.fmu_build import build_fmu
from models.fmu_runtime import ENVIRONMENT_FILE, ENVIRONMENT_VARIABLE
from tests.support.shipped import REPO_ROOT, SHIP_SMALL_SCENE

COMPONENT = "models.level_ice:FittedIceResistance"  # the lightest FMU: numpy only at run time
SITE_PACKAGES = sysconfig.get_paths()["purelib"]


class _Fmus(dict):
    """The component's FMU as usual ("plain") and with its code embedded ("embedded"), each
    built on first use (a build takes seconds)."""

    def __init__(self, out: Path):
        super().__init__()
        self.out = out

    def __missing__(self, kind):
        options = {"embed_code": True} if kind == "embedded" else {}
        self[kind] = build_fmu(COMPONENT, self.out / kind, **options)
        return self[kind]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return _Fmus(tmp_path_factory.mktemp("portable_fmus"))


def _with_environment_file(fmu: Path, text: str, out: Path) -> Path:
    """A copy of ``fmu`` whose environment declaration is ``text``."""
    out.mkdir(parents=True, exist_ok=True)
    target = out / fmu.name
    with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(target, "w") as copy:
        for info in source.infolist():
            data = source.read(info)
            if info.filename == f"resources/{ENVIRONMENT_FILE}":
                data = text.encode()
            copy.writestr(info, data)
    return target


def _declared_lines(fmu: Path) -> list[str]:
    with zipfile.ZipFile(fmu) as archive:
        return archive.read(f"resources/{ENVIRONMENT_FILE}").decode().splitlines()


def test_a_missing_environment_fails_instantiate_with_one_message(fmus, tmp_path, capfd):
    """The recorded folders replaced by one that does not exist (an FMU moved to another
    machine): fmi2Instantiate gives no instance and one fmi2Error line naming the folder, the
    variable that points the FMU elsewhere and --embed-code; no traceback.  Before: the FMU
    instantiated from whatever the host process had imported."""
    lines = [line for line in _declared_lines(fmus["plain"])
             if line.startswith(("#", "requires", "embedded"))]
    broken = _with_environment_file(fmus["plain"], "/nonexistent/site-packages\n" +
                                    "\n".join(lines) + "\n", tmp_path)
    md = read_model_description(str(broken))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(broken)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="moved")
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave.instantiate(loggingOn=True)  # fmpy's logger prints "[STATUS] message"
    out, err = capfd.readouterr()
    logged = [line for line in (out + err).splitlines() if line.strip()]
    assert len(logged) == 1, logged
    assert logged[0].startswith("[ERROR] FittedIceResistance FMU: cannot start")
    for needed in ("/nonexistent/site-packages", ENVIRONMENT_VARIABLE, "--embed-code"):
        assert needed in logged[0]
    assert "Traceback" not in out + err


def test_a_c_host_gets_the_same_one_message_as_fmi2Error(fmus, tmp_path):
    """The same moved FMU in the plain C host with a clean environment: exit status 5 (no
    instance), one log line with status 3 (fmi2Error) naming the missing package and folder.
    Before: pythonfmu's 'Fatal py exception' with status 4 (fmi2Fatal)."""
    from tests.support.fmu_hosts import CLEAN_ENVIRONMENT, run_c_host

    lines = [line for line in _declared_lines(fmus["plain"]) if line.startswith("requires")]
    broken = _with_environment_file(fmus["plain"], "/nonexistent/venv\n" + "\n".join(lines),
                                    tmp_path)
    errors: list[str] = []
    with pytest.raises(AssertionError, match="exited with status 5"):
        run_c_host(broken, {}, {"hull.vx": 1.0}, 1, 0.1, env=CLEAN_ENVIRONMENT, stderr=errors)
    logged = [line for line in errors[0].splitlines() if line.startswith("[")]
    assert len(logged) == 1, errors[0]
    assert logged[0].startswith("[c_host] status 3 ")
    assert "/nonexistent/venv" in logged[0] and "ice-ridge-dem" in logged[0]
    assert "Traceback" not in errors[0]


def test_the_declaration_names_folders_packages_and_versions(fmus):
    from importlib.metadata import version

    plain, embedded = _declared_lines(fmus["plain"]), _declared_lines(fmus["embedded"])
    assert SITE_PACKAGES in plain and f"source {REPO_ROOT}" in plain  # an editable install
    for name in ("numpy", "numba", "scipy"):
        assert f"requires {name} {version(name)} {name}" in plain
        assert f"requires {name} {version(name)} {name}" in embedded
    assert f"requires ice-ridge-dem {version('ice-ridge-dem')} dem_core,models" in plain
    assert any(line.startswith("embedded dem_core,models ") for line in embedded)
    assert not any(str(REPO_ROOT) in line for line in embedded)


# ------------------------------------------------------------------------------------------
_PROBE = '''\
"""A FittedIceResistance whose force goes through a numba function cached with cache=True."""
import numba

from models.level_ice import FittedIceResistance


@numba.njit(cache=True)
def _same(x):
    return x * 1.0


class NumbaProbe(FittedIceResistance):
    def resistance(self, v):
        return _same(super().resistance(v))
'''

_RUN_FMU = '''\
import sys
from fmpy import simulate_fmu

result = simulate_fmu(sys.argv[1], stop_time=0.3, output_interval=0.1,
                      start_values={"hull.vx": 0.5})
print(repr([tuple(float(v) for v in row) for row in result]))
print("models from", sys.modules["models"].__file__)
'''


def test_numba_caches_into_a_user_cache_not_into_a_read_only_package(tmp_path, monkeypatch):
    """The project packages copied to a folder made read-only (an installed package; as root
    the mode does not stop a write, so every file is listed before and after) and named by
    RIDGE_FMU_PYTHONPATH: the FMU instantiates and steps in a fresh process, the cache=True
    function's machine code goes to $XDG_CACHE_HOME/ice-ridge-dem/numba, nothing is written
    under the copy.  Before: numba wrote its index and code into the copy's __pycache__."""
    package, probe = tmp_path / "installed", tmp_path / "probe"
    for name in ("models", "dem_core"):
        shutil.copytree(REPO_ROOT / name, package / name,
                        ignore=shutil.ignore_patterns("__pycache__"))
    (probe / "ridge_probe").mkdir(parents=True)
    (probe / "ridge_probe" / "__init__.py").write_text("")
    (probe / "ridge_probe" / "probe.py").write_text(_PROBE)
    monkeypatch.syspath_prepend(str(probe))  # the build imports the probe from there
    fmu = build_fmu("ridge_probe.probe:NumbaProbe", tmp_path / "fmu")
    for folder in (package, probe):
        compileall.compile_dir(str(folder), quiet=1)  # installed packages come with their .pyc
    before = sorted(p for folder in (package, probe) for p in folder.rglob("*"))
    for path in [package, probe, *before]:
        path.chmod(path.stat().st_mode & ~0o222)
    cache, home = tmp_path / "xdg", tmp_path / "home"
    home.mkdir()
    script = tmp_path / "run_fmu.py"
    script.write_text(_RUN_FMU)
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("NUMBA_CACHE", "PYTHON", "RIDGE_CACHE"))}
    env.update({ENVIRONMENT_VARIABLE: os.pathsep.join([SITE_PACKAGES, str(package), str(probe)]),
                "XDG_CACHE_HOME": str(cache), "HOME": str(home), "NUMBA_NUM_THREADS": "1"})
    try:
        result = subprocess.run([sys.executable, str(script), str(fmu)], capture_output=True,
                                text=True, env=env, cwd=tmp_path, timeout=300)
        after = sorted(p for folder in (package, probe) for p in folder.rglob("*"))
    finally:
        for folder in (package, probe):
            for path in [folder, *folder.rglob("*")]:
                path.chmod(path.stat().st_mode | 0o200)
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"models from {package}" in result.stdout  # the read-only copy ran
    assert [str(p) for p in after] == [str(p) for p in before]
    cached = sorted(p.name for p in (cache / "ice-ridge-dem" / "numba").rglob("*.nb*"))
    assert any(name.startswith("probe._same") for name in cached), cached


def test_numba_cache_dir_set_by_the_user_stands(fmus, tmp_path):
    """NUMBA_CACHE_DIR set (even empty: numba's default, next to the sources) is not replaced;
    the FMU sets it only when the user did not: under the project's cache folder
    ($RIDGE_CACHE_DIR, default $XDG_CACHE_HOME/ice-ridge-dem).  An FMU that runs the source
    checkout it was built from (an editable install: the CLI's cache is next to its sources)
    leaves numba's default."""
    script = tmp_path / "show.py"
    script.write_text(textwrap.dedent('''\
        import os, sys
        from fmpy import simulate_fmu
        simulate_fmu(sys.argv[1], stop_time=0.1, output_interval=0.1)
        print(repr(os.environ.get("NUMBA_CACHE_DIR")))
    '''))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_CACHE", "RIDGE_CACHE"))}
    env.update({"XDG_CACHE_HOME": str(tmp_path / "xdg")})
    seen = {}
    cases = (("unset", {}), ("empty", {"NUMBA_CACHE_DIR": ""}),
             ("chosen", {"NUMBA_CACHE_DIR": str(tmp_path / "mine")}),
             ("project cache", {"RIDGE_CACHE_DIR": str(tmp_path / "ridge_cache")}))
    cases += (("checkout", {}),)
    for label, extra in cases:
        run_env = {**env, **extra}
        fmu = fmus["plain" if label == "checkout" else "embedded"]
        result = subprocess.run([sys.executable, str(script), str(fmu)], text=True,
                                capture_output=True, env=run_env, cwd=tmp_path, timeout=300)
        assert result.returncode == 0, result.stderr[-2000:]
        seen[label] = result.stdout.strip().splitlines()[-1]
    assert seen == {"unset": repr(str(tmp_path / "xdg" / "ice-ridge-dem" / "numba")),
                    "empty": "''", "chosen": repr(str(tmp_path / "mine")),
                    "project cache": repr(str(tmp_path / "ridge_cache" / "numba")),
                    "checkout": "None"}


# ------------------------------------------------------------------------------------------
def test_the_guid_hashes_the_model_code(tmp_path, monkeypatch):
    """Same build twice: same GUID; one byte changed in one of the project files the FMU runs
    (models/level_ice.py, given to the build as a changed copy): another GUID.  Before, the
    GUID hashed the archive only, which holds no model code."""
    import models.fmu_build as fmu_build

    def guid(path):
        return read_model_description(str(path)).guid

    first = guid(build_fmu(COMPONENT, tmp_path / "a"))
    assert guid(build_fmu(COMPONENT, tmp_path / "b")) == first
    real_files = fmu_build.package_files
    names = [name for name, _ in real_files(["models"])]
    assert "models/level_ice.py" in names and "models/fmu_runtime.py" in names
    assert not any("__pycache__" in name or name.endswith(".pyc") for name in names)
    changed = tmp_path / "level_ice.py"
    changed.write_bytes((REPO_ROOT / "models" / "level_ice.py").read_bytes() + b" ")

    def with_one_changed_byte(packages):
        return [(name, changed if name == "models/level_ice.py" else path)
                for name, path in real_files(packages)]

    monkeypatch.setattr(fmu_build, "package_files", with_one_changed_byte)
    assert guid(build_fmu(COMPONENT, tmp_path / "c")) != first


# ------------------------------------------------------------------------------------------
def _third_party_only(folder: Path) -> Path:
    """A site-packages folder holding this environment's packages but not the project (no
    editable finder, no ice-ridge-dem metadata): links to the real entries."""
    folder.mkdir()
    for entry in Path(SITE_PACKAGES).iterdir():
        lowered = entry.name.lower()
        if "ice_ridge_dem" in lowered or lowered.startswith("__editable__"):
            continue
        (folder / entry.name).symlink_to(entry)
    return folder


def test_an_embedded_code_fmu_runs_without_the_source_tree(fmus, tmp_path):
    """A fresh Python without its site-packages (-S), the third-party packages from a folder
    that does not hold the project: the embedded-code FMU runs its own code -- copied once from
    its resources to <cache>/ice-ridge-dem/code/<digest>, the same path at every load so that
    numba's cache (keyed by the sources' path) serves the next load -- and gives the plain
    FMU's outputs bit for bit; the plain FMU cannot start there and says so."""
    site = _third_party_only(tmp_path / "site")
    script = tmp_path / "run_fmu.py"
    script.write_text(_RUN_FMU)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "RIDGE_CACHE"))}
    cache = tmp_path / "xdg"
    env.update({"PYTHONPATH": str(site), ENVIRONMENT_VARIABLE: str(site),
                "NUMBA_NUM_THREADS": "1", "XDG_CACHE_HOME": str(cache)})

    def run(fmu, environment):
        return subprocess.run([sys.executable, "-S", str(script), str(fmu)], capture_output=True,
                              text=True, env=environment, cwd=tmp_path, timeout=300)

    embedded = run(fmus["embedded"], env)
    assert embedded.returncode == 0, embedded.stderr[-3000:]
    rows, origin = embedded.stdout.strip().splitlines()[-2:]
    (code,) = (cache / "ice-ridge-dem" / "code").iterdir()
    assert origin == f"models from {code / 'models' / '__init__.py'}"
    again = run(fmus["embedded"], env)  # unpacked anew by fmpy: the same copy of the code
    assert again.stdout.strip().splitlines()[-2:] == [rows, origin]
    plain = run(fmus["plain"], {k: v for k, v in env.items() if k != ENVIRONMENT_VARIABLE}
                | {"PYTHONPATH": f"{site}{os.pathsep}{REPO_ROOT}"})
    assert plain.returncode == 0, plain.stderr[-3000:]
    assert plain.stdout.strip().splitlines()[-2] == rows  # repr of every float: bit for bit
    assert len(eval(rows)) == 4
    refused = run(fmus["plain"], env)
    assert refused.returncode != 0
    assert "is not importable: no module dem_core, models" in refused.stdout + refused.stderr


def test_an_embedded_code_fmu_runs_in_the_c_host_without_the_source_tree(fmus, tmp_path):
    """The plain C host, clean environment, the third-party packages from a folder without the
    project: the embedded-code FMU gives the plain FMU's outputs (fmpy, this process) bit for
    bit; its code copy is made in RIDGE_CACHE_DIR."""
    from tests.support.fmu_hosts import CLEAN_ENVIRONMENT, run_c_host, run_fmpy

    site, cache = _third_party_only(tmp_path / "site"), tmp_path / "cache"
    inputs = {"hull.vx": [0.5, 0.7, 0.9, -0.4]}
    host = run_c_host(fmus["embedded"], {}, inputs, 3, 0.1,
                      env={**CLEAN_ENVIRONMENT, ENVIRONMENT_VARIABLE: str(site),
                           "RIDGE_CACHE_DIR": str(cache)})
    assert host == run_fmpy(fmus["plain"], {}, inputs, 3, 0.1)
    (code,) = (cache / "code").iterdir()
    assert sorted(p.name for p in code.iterdir()) == ["dem_core", "models"]


# ------------------------------------------------------------------------------------------
_SLOW_CLEANUP = '''\
import shutil
import sys
import time

_rmtree = shutil.rmtree


def slow_rmtree(*args, **kwargs):
    time.sleep(0.05)  # a slow disk: the second Ctrl-C lands while a folder is being removed
    return _rmtree(*args, **kwargs)


shutil.rmtree = slow_rmtree
from ridge_cli.main import main

sys.exit(main(sys.argv[1:]))
'''


def test_two_interrupts_during_a_build_leave_no_temporary_folder(tmp_path):
    """``ridge fmus`` in a subprocess with TMPDIR of its own; when pythonfmu's folder appears,
    SIGINT, then SIGINT 0.01 s later (folder removal slowed to 50 ms, so that the second lands
    during it): exit status 130, one line, TMPDIR empty, no partial FMU.  Before: the second
    interrupt stopped the removal and the folder stayed."""
    tmp, out = tmp_path / "tmp", tmp_path / "out"
    tmp.mkdir()
    script = tmp_path / "ridge_slow_cleanup.py"
    script.write_text(_SLOW_CLEANUP)
    env = {**os.environ, "TMPDIR": str(tmp), "NUMBA_NUM_THREADS": "1", "PYTHONPATH": str(REPO_ROOT)}
    process = subprocess.Popen([sys.executable, str(script), "fmus", "-o", str(out), "--only",
                                "FittedIceResistance", "--no-progress"], env=env, cwd=tmp_path,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    # pythonfmu's own folder: its builder is then zipping (pure Python), so the first
    # interrupt unwinds at once into the folders' removal
    while not any(p.name.startswith("pythonfmu_") for p in tmp.iterdir()):
        assert process.poll() is None and time.monotonic() < deadline, "the build never started"
        time.sleep(0.001)
    process.send_signal(signal.SIGINT)
    time.sleep(0.01)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["ridge fmus: interrupted; nothing written"], stderr
    assert list(tmp.iterdir()) == []
    assert not out.exists() or list(out.iterdir()) == []


# ------------------------------------------------------------------------------------------
def _scene_with_its_ridge():
    from dem_core.config.scene import load_scene
    from ridge_cli.cmd_ship import shipped_ridge

    scene_path = SHIP_SMALL_SCENE
    return scene_path, shipped_ridge(load_scene(scene_path))


def test_an_embedded_ridge_fmu_carries_the_three_packages(tmp_path):
    """``ridge fmu --embed-code``: fmu_ridge, models and dem_core in the resources, the source
    folder not in the declaration; written as -o names it while a Ridge.fmu built before in the
    same folder stays as it was (before, a build to another name replaced Ridge.fmu, then
    moved it onto the target)."""
    from ridge_cli.main import main

    scene, ridge = _scene_with_its_ridge()
    assert main(["fmu", str(scene), "--ridge", str(ridge), "-o", str(tmp_path / "Ridge.fmu")]) == 0
    first = (tmp_path / "Ridge.fmu").read_bytes()
    assert main(["fmu", str(scene), "--ridge", str(ridge), "-o", str(tmp_path / "Embedded.fmu"),
                 "--embed-code"]) == 0
    assert (tmp_path / "Ridge.fmu").read_bytes() == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["Embedded.fmu", "Ridge.fmu"]
    with zipfile.ZipFile(tmp_path / "Embedded.fmu") as archive:
        names = archive.namelist()
        declared = archive.read(f"resources/{ENVIRONMENT_FILE}").decode().splitlines()
    for module in ("fmu_ridge/ridge_element.py", "models/fmu_runtime.py", "dem_core/engine/forces.py"):
        assert f"resources/{module}" in names
    assert not any("__pycache__" in name for name in names)
    assert any(line.startswith("embedded dem_core,fmu_ridge,models ") for line in declared)
    assert str(REPO_ROOT) not in declared
    guids = {read_model_description(str(tmp_path / n)).guid for n in ("Ridge.fmu", "Embedded.fmu")}
    assert len(guids) == 2
