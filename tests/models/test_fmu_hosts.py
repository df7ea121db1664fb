"""The FMUs in hosts other than fmpy (issue 18).

* A plain C host (``tests/c_host/fmu_host.c``, compiled with the machine's ``cc``) runs every
  catalog FMU in a subprocess with a clean environment (no PYTHONPATH, no LD_PRELOAD, a bare
  PATH): each loads, steps, gives the same outputs as fmpy bit for bit, and the host exits 0.
  ``tests/fmu_hosts.py`` holds the reusable drivers (e.g. for the ridge FMU).
* libcosim (OSP, a Jacobi master) runs the ship system at h = 0.1 s stably and within 2 % of
  the monolithic run's surge velocity at 30 s.
"""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from models.fmu_adapter import ENVIRONMENT_VARIABLE, NATIVE_HELPER, fmu_names, load_component
from models.fmu_catalog import SHIP_COMPONENTS

from tests.support.fmu_hosts import CLEAN_ENVIRONMENT, run_c_host, run_fmpy


#: Inputs that move every output (a ship going ahead, heaving and pitching; forces on the body).
def _host_inputs(cls, steps):
    inputs = {}
    for i, (name, var) in enumerate(cls.signals("input")):
        leaf = name.split(".")[-1]
        base = {"vx": 1.2, "n": 8.0, "z": -0.12}.get(leaf, 0.0)
        scale = 1.0e3 if var.unit in ("N", "N.m") else 0.02
        if leaf == "fz" and name.startswith("hydrostatics"):
            base = 1.45e4  # about the weight, so the body stays near the waterline
        inputs[name] = [base + scale * math.sin(0.9 * k + 0.7 * i) for k in range(steps + 1)]
    return inputs


@pytest.mark.parametrize("component_path", SHIP_COMPONENTS,
                         ids=[fmu_names(p).model_identifier for p in SHIP_COMPONENTS])
def test_every_fmu_runs_in_a_c_host_with_a_clean_environment(ship_component_fmus, component_path):
    cls = load_component(component_path)
    path = ship_component_fmus[cls.__name__]
    steps, h = 6, 0.05
    inputs = _host_inputs(cls, steps)
    parameters = {"LinearSpringDamper": {"stiffness_x": 2.0e4, "stiffness_z": 3.0e4, "damping_wy": 1e3},
                  "Propeller": {"blades": 5}}.get(cls.__name__, {})
    host = run_c_host(path, parameters, inputs, steps, h)
    reference = run_fmpy(path, parameters, inputs, steps, h)
    assert host == reference  # same code, same interpreter build: bit for bit
    varying = [name for name in host if name != "time" and len(set(host[name])) > 1]
    assert varying, "the inputs move at least one output"


@pytest.mark.parametrize("name", ["Hydrostatics", "Propeller"])
def test_the_interpreter_is_finalised_at_exit_when_the_host_deleted_the_fmu(ship_component_fmus,
                                                                            name):
    """ecos and OMSimulator delete their unzipped copy of the FMU before they unload it, and
    ecos writes the resource URI as file:////tmp/...: the exit handler must still finalise the
    interpreter before the exit-time destructors of the libraries loaded after the FMU (numba's
    libllvmlite, scipy's C++ modules).  Before issue 32 the handler re-opened the binary by the
    path spelled from that URI, found nothing, and pythonfmu's own late teardown crashed ecos at
    exit (Hydrostatics: 5/5 runs rc 139).  RIDGE_FMU_DEBUG_EXIT=1 makes the handler say it ran;
    benchmarks/c_host_exit.py counts exit codes over many runs, ecos included."""
    cls = load_component(next(p for p in SHIP_COMPONENTS if p.endswith(f":{name}")))
    errors: list[str] = []
    out = run_c_host(ship_component_fmus[name], {}, _host_inputs(cls, 3), 3, 0.05,
                     delete_before_free=True, uri_extra_slash=True, env={**CLEAN_ENVIRONMENT, "RIDGE_FMU_DEBUG_EXIT": "1"},
                     stderr=errors)
    assert len(out["time"]) == 4
    assert "ridge_fmu: exit handler ran 1 pythonfmu finaliser(s)" in errors[0]


def test_the_binary_declares_libpython_through_the_helper(ship_component_fmus):
    import sysconfig
    import zipfile

    patchelf = shutil.which("patchelf", path=os.pathsep.join(
        [sysconfig.get_path("scripts"), os.environ.get("PATH", "")]))
    with (tempfile.TemporaryDirectory() as work,
          zipfile.ZipFile(ship_component_fmus["Propeller"]) as fmu):
        fmu.extractall(work)
        binaries = Path(work) / "binaries" / "linux64"
        needed = subprocess.run([patchelf, "--print-needed", str(binaries / "Propeller.so")],
                                capture_output=True, text=True, check=True).stdout.split()
        rpath = subprocess.run([patchelf, "--print-rpath", str(binaries / "Propeller.so")],
                               capture_output=True, text=True, check=True).stdout.strip()
        helper_needs = subprocess.run([patchelf, "--print-needed", str(binaries / NATIVE_HELPER)],
                                      capture_output=True, text=True, check=True).stdout.split()
    assert NATIVE_HELPER in needed
    assert rpath.split(":")[0] == "$ORIGIN"
    assert sysconfig.get_config_var("INSTSONAME") in helper_needs


def test_environment_variable_replaces_the_recorded_folders(ship_component_fmus):
    """RIDGE_FMU_PYTHONPATH replaces the folders recorded at build time: pointing it at an
    empty folder, the FMU cannot import its package and fmi2Instantiate fails with a message
    naming the variable -- a clean failure (exit status 5), not a crash."""
    with tempfile.TemporaryDirectory() as empty:
        with pytest.raises(AssertionError, match="exited with status 5") as info:
            run_c_host(ship_component_fmus["FittedIceResistance"], {}, {"hull.vx": 1.0}, 1, 0.1,
                       env={**CLEAN_ENVIRONMENT, ENVIRONMENT_VARIABLE: empty})
    assert ENVIRONMENT_VARIABLE in str(info.value)


def test_a_percent_sign_in_a_logged_message_reaches_the_host_as_typed(ship_component_fmus, capfd):
    """FMI loggers take the message as a printf format (the C host's and fmpy's do), and
    pythonfmu hands the slave's text over as that format: a file name with '%d-%s-%n' typed
    by the user read garbage in fmpy ('3-') and segfaulted the C host.  Now both show it as
    typed, and the C host's run ends at the failed instance's first doStep (fmi2Discard: its
    exit status 12)."""
    name = "/no/such/%d-%s-%n.csv"
    errors: list[str] = []
    with pytest.raises(AssertionError, match="exited with status 12"):
        run_c_host(ship_component_fmus["OpenWaterResistance"], {"curve_csv": name},
                   {"hull.vx": 1.0}, 1, 0.1, stderr=errors)
    logged = [line for line in errors[0].splitlines() if line.startswith("[c_host] status 3")]
    assert logged and f"file '{name}' does not exist" in logged[0]
    md = read_model_description(str(ship_component_fmus["OpenWaterResistance"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid,
                    unzipDirectory=extract(str(ship_component_fmus["OpenWaterResistance"])),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="typed")
    fmu.instantiate(loggingOn=True)  # fmpy's default logger prints "[STATUS] message"
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.setString([vr["curve_csv"]], [name])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
    finally:
        fmu.freeInstance()
    out = capfd.readouterr().out
    assert f"[ERROR] OpenWaterResistance (typed): initialisation failed: ValueError: curve_csv: " \
           f"file '{name}' does not exist" in out


def test_hydrostatics_fmu_writes_nothing_outside_its_folder(ship_component_fmus, tmp_path):
    """A fresh process with an empty home and cache folder: the FMU reads its bundled table
    and leaves both empty (before issue 18 it wrote a 364 kB table to ~/.cache)."""
    home, cache = tmp_path / "home", tmp_path / "cache"
    home.mkdir()
    cache.mkdir()
    out = run_c_host(ship_component_fmus["Hydrostatics"], {}, {"hull.z": -0.12}, 2, 0.1,
                     env={**CLEAN_ENVIRONMENT, "HOME": str(home), "RIDGE_CACHE_DIR": str(cache)})
    assert all(math.isfinite(v) and v > 0 for v in out["force.fz"])
    assert list(home.iterdir()) == [] and list(cache.iterdir()) == []


# ------------------------------------------------------------------------------------------
_STATE = ("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz",
          "ax", "ay", "az", "alpha_x", "alpha_y", "alpha_z")
_WRENCH = ("fx", "fy", "fz", "mx", "my", "mz")


def run_ship_in_libcosim(fmus: dict[str, Path], h: float, t_end: float, n: float):
    """Ship rigid body + hydrostatics + fitted ice resistance + propeller in libcosim's
    fixed-step (Jacobi) master; returns (time, vx, z) lists."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    names = {"ship": "ShipRigidBody", "hydrostatics": "Hydrostatics",
             "level_ice": "FittedIceResistance", "propeller": "Propeller"}
    execution = CosimExecution.from_step_size(int(round(h * 1e9)))
    index, vr = {}, {}
    for instance, name in names.items():
        index[instance] = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmus[name]),
                                                                    instance_name=instance))
        vr[instance] = {v.name: v.valueReference
                        for v in read_model_description(str(fmus[name])).modelVariables}
    for element in ("hydrostatics", "level_ice", "propeller"):
        for var in _STATE:
            status = execution.connect_real_variables(index["ship"], vr["ship"][f"state.{var}"],
                                                      index[element], vr[element][f"hull.{var}"])
            assert status == 0  # libcosim's success code
        for c in _WRENCH:
            status = execution.connect_real_variables(index[element], vr[element][f"force.{c}"],
                                                      index["ship"], vr["ship"][f"{element}.{c}"])
            assert status == 0
    assert execution.real_initial_value(index["propeller"], vr["propeller"]["n"], n)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    time, vx, z = [], [], []
    for k in range(int(round(t_end / h))):
        assert execution.step()
        a, b = observer.last_real_values(index["ship"], [vr["ship"]["state.vx"], vr["ship"]["state.z"]])
        time.append((k + 1) * h)
        vx.append(a)
        z.append(b)
    return time, vx, z


def test_ship_system_in_libcosim_at_h_0_1_is_stable_and_matches_monolithic(ship_component_fmus):
    """libcosim steps every FMU from the same communication point (Jacobi); the force
    elements' input extrapolation removes the one-step force lag that made heave limit-cycle
    (0.65 m) at h = 0.1 s.  Reference: the monolithic Gauss-Seidel run at h = 0.01 s."""
    from models.system import assemble_ship_system
    from models.propeller import self_propulsion_rate_table9

    n = self_propulsion_rate_table9()
    system = assemble_ship_system({"hydrostatics", "level_ice", "propeller"}, {"n": n}, h=0.01)
    system.record(["ship.state.vx", "ship.state.z"])
    reference = system.run(30.0)
    time, vx, z = run_ship_in_libcosim(ship_component_fmus, 0.1, 30.0, n)
    assert time[-1] == pytest.approx(30.0)
    assert all(math.isfinite(v) for v in vx + z)
    assert vx[-1] == pytest.approx(reference["ship.state.vx"][-1], rel=0.02)
    last_5s = z[-50:]
    assert max(last_5s) - min(last_5s) < 1e-3  # settled: no limit cycle in heave
    assert z[-1] == pytest.approx(reference["ship.state.z"][-1], abs=5e-3)
