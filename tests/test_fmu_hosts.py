"""The FMUs in hosts other than fmpy (issue 18).

* A plain C host (``tests/c_host/fmu_host.c``, compiled with the machine's ``cc``) runs every
  catalog FMU in a subprocess with a clean environment (no PYTHONPATH, no LD_PRELOAD, a bare
  PATH): each loads, steps, gives the same outputs as fmpy bit for bit, and the host exits 0.
  :func:`run_c_host` is the reusable driver (e.g. for the ridge FMU).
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
from typing import Mapping, Sequence

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from models.fmu_adapter import ENVIRONMENT_VARIABLE, NATIVE_HELPER, build_fmu, fmu_names, load_component
from models.fmu_catalog import SHIP_COMPONENTS

HOST_SOURCE = Path(__file__).parent / "c_host" / "fmu_host.c"
#: The environment the C host runs in: nothing that points at Python or preloads a library. The
#: machine's BLAS kernel choice is kept (OpenBLAS reads OPENBLAS_CORETYPE, e.g. "Haswell"; where
#: the machine sets it, a host without it picks another kernel and the hydrostatic and DEM
#: outputs differ from fmpy's in the last bit), so the host runs the numerical code fmpy runs.
_BLAS_KERNEL_VARIABLES = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OPENBLAS_NUM_THREADS",
                          "OMP_NUM_THREADS", "MKL_DEBUG_CPU_TYPE", "MKL_NUM_THREADS")
CLEAN_ENVIRONMENT = {"PATH": "/usr/bin:/bin",
                     **{k: os.environ[k] for k in _BLAS_KERNEL_VARIABLES if k in os.environ}}
_HOST_BINARY: list[Path] = []


def compile_c_host() -> Path:
    """Compile tests/c_host/fmu_host.c with ``cc`` once per process; return the executable."""
    if not _HOST_BINARY:
        compiler = shutil.which("cc") or shutil.which("gcc")
        if compiler is None:
            pytest.skip("no C compiler (cc) on this machine")
        out = Path(tempfile.mkdtemp(prefix="fmu_c_host_")) / "fmu_host"
        subprocess.run([compiler, "-O1", "-Wall", "-Werror", "-o", str(out), str(HOST_SOURCE), "-ldl"],
                       check=True, capture_output=True, text=True)
        _HOST_BINARY.append(out)
    return _HOST_BINARY[0]


def _series(value, steps: int) -> list[float]:
    if isinstance(value, (int, float)):
        return [float(value)] * (steps + 1)
    values = [float(v) for v in value]
    if len(values) != steps + 1:
        raise ValueError(f"an input sequence needs steps + 1 = {steps + 1} values, got {len(values)}")
    return values


def run_c_host(fmu_path, parameters: Mapping[str, object], inputs: Mapping[str, float | Sequence[float]],
               steps: int, step_size: float, *, outputs: Sequence[str] | None = None,
               env: Mapping[str, str] | None = None, timeout: float = 300.0,
               delete_before_free: bool = False, uri_extra_slash: bool = False,
               stderr: list | None = None) -> dict[str, list[float]]:
    """Run an FMU through the C host in a subprocess and return its outputs.

    ``parameters``: {name: value} set before initialisation (Real, Integer, Boolean or String,
    by the modelDescription).  ``inputs``: {name: value or steps + 1 values}: value 0 is set in
    initialisation mode, value k before the k-th doStep (from (k - 1) h to k h).  ``outputs``:
    the Real variables returned (default: every output).  ``env``: the host's environment
    (default :data:`CLEAN_ENVIRONMENT`).  ``delete_before_free``: the host deletes the unzipped
    FMU after fmi2Terminate, before fmi2FreeInstance, dlclose and exit (as ecos and
    OMSimulator do with their temporary copy).  ``uri_extra_slash``: the resource URI
    ``file:///<dir>/resources`` as ecos 0.7.2 writes it (the FMU sees its folder as ``//<dir>``,
    another spelling of the path the host loaded the binary from).  ``stderr``: a list that
    gets the host's standard error appended.  Returns {"time": [0, h, ..., steps h], name: [value
    after initialisation, after step 1, ...]}.  Raises AssertionError with the host's stderr
    if the host exits with a non-zero status (a failed FMI call or a crash, e.g. at exit).
    """
    fmu_path = Path(fmu_path)
    md = read_model_description(str(fmu_path))
    variables = {v.name: v for v in md.modelVariables}
    if outputs is None:
        outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    with tempfile.TemporaryDirectory(prefix="fmu_c_host_run_") as work:
        unzipped = extract(str(fmu_path), os.path.join(work, "fmu"))
        lines = [f"{unzipped} {md.coSimulation.modelIdentifier} {md.guid} {int(steps)} "
                 f"{float(step_size)!r} {len(parameters)} {len(inputs)} {len(outputs)}"]
        for name, value in parameters.items():
            var = variables[name]
            kind = var.type[0]
            text = {"R": lambda v: repr(float(v)), "I": lambda v: str(int(v)),
                    "B": lambda v: str(int(bool(v))), "S": str}[kind](value)
            lines.append(f"{kind} {var.valueReference} {text}")
        for name, value in inputs.items():
            lines.append(f"{variables[name].valueReference} "
                         + " ".join(repr(v) for v in _series(value, steps)))
        lines += [str(variables[name].valueReference) for name in outputs]
        spec = os.path.join(work, "spec.txt")
        Path(spec).write_text("\n".join(lines) + "\n")
        command = [str(compile_c_host()), spec]
        command += ["--delete-before-free"] * delete_before_free + ["--uri-extra-slash"] * uri_extra_slash
        result = subprocess.run(command, capture_output=True, text=True,
                                env=dict(CLEAN_ENVIRONMENT if env is None else env),
                                timeout=timeout, cwd=work)
    if stderr is not None:
        stderr.append(result.stderr)
    assert result.returncode == 0, (f"C host exited with status {result.returncode}\n"
                                    f"stdout:\n{result.stdout[-2000:]}\nstderr:\n{result.stderr[-4000:]}")
    rows = [[float(x) for x in line.split()] for line in result.stdout.splitlines() if line.strip()]
    assert len(rows) == steps + 1, result.stdout
    out = {"time": [row[0] for row in rows]}
    for i, name in enumerate(outputs):
        out[name] = [row[i + 1] for row in rows]
    return out


def run_fmpy(fmu_path, parameters, inputs, steps, step_size, outputs=None) -> dict[str, list[float]]:
    """The same protocol as :func:`run_c_host`, through fmpy in this process."""
    md = read_model_description(str(fmu_path))
    variables = {v.name: v for v in md.modelVariables}
    if outputs is None:
        outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fmpy")
    fmu.instantiate()
    series = {name: _series(value, steps) for name, value in inputs.items()}
    out_vr = [variables[n].valueReference for n in outputs]
    try:
        fmu.setupExperiment(startTime=0.0)
        for name, value in parameters.items():
            vr, kind = [variables[name].valueReference], variables[name].type
            {"Real": lambda: fmu.setReal(vr, [float(value)]),
             "Integer": lambda: fmu.setInteger(vr, [int(value)]),
             "Boolean": lambda: fmu.setBoolean(vr, [bool(value)]),
             "String": lambda: fmu.setString(vr, [str(value)])}[kind]()
        fmu.enterInitializationMode()
        rows, t = [], 0.0
        for k in range(steps + 1):
            for name, values in series.items():
                fmu.setReal([variables[name].valueReference], [values[k]])
            if k == 0:
                fmu.exitInitializationMode()
            else:
                fmu.doStep(t, step_size)
                t = k * step_size
            rows.append([t] + list(fmu.getReal(out_vr)))
        fmu.terminate()
    finally:
        fmu.freeInstance()
    out = {"time": [row[0] for row in rows]}
    for i, name in enumerate(outputs):
        out[name] = [row[i + 1] for row in rows]
    return out


@pytest.fixture(scope="module")
def host_fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("host_fmus")
    return {fmu_names(path).model_identifier: build_fmu(path, out) for path in SHIP_COMPONENTS}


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
def test_every_fmu_runs_in_a_c_host_with_a_clean_environment(host_fmus, component_path):
    cls = load_component(component_path)
    path = host_fmus[cls.__name__]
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
def test_the_interpreter_is_finalised_at_exit_when_the_host_deleted_the_fmu(host_fmus, name):
    """ecos and OMSimulator delete their unzipped copy of the FMU before they unload it, and
    ecos writes the resource URI as file:////tmp/...: the exit handler must still finalise the
    interpreter before the exit-time destructors of the libraries loaded after the FMU (numba's
    libllvmlite, scipy's C++ modules).  Before issue 32 the handler re-opened the binary by the
    path spelled from that URI, found nothing, and pythonfmu's own late teardown crashed ecos at
    exit (Hydrostatics: 5/5 runs rc 139).  RIDGE_FMU_DEBUG_EXIT=1 makes the handler say it ran;
    benchmarks/c_host_exit.py counts exit codes over many runs, ecos included."""
    cls = load_component(next(p for p in SHIP_COMPONENTS if p.endswith(f":{name}")))
    errors: list[str] = []
    out = run_c_host(host_fmus[name], {}, _host_inputs(cls, 3), 3, 0.05, delete_before_free=True,
                     uri_extra_slash=True, env={**CLEAN_ENVIRONMENT, "RIDGE_FMU_DEBUG_EXIT": "1"},
                     stderr=errors)
    assert len(out["time"]) == 4
    assert "ridge_fmu: exit handler ran 1 pythonfmu finaliser(s)" in errors[0]


def test_the_binary_declares_libpython_through_the_helper(host_fmus):
    import sysconfig
    import zipfile

    patchelf = shutil.which("patchelf", path=os.pathsep.join(
        [sysconfig.get_path("scripts"), os.environ.get("PATH", "")]))
    with tempfile.TemporaryDirectory() as work, zipfile.ZipFile(host_fmus["Propeller"]) as fmu:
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


def test_environment_variable_replaces_the_recorded_folders(host_fmus):
    """RIDGE_FMU_PYTHONPATH replaces the folders recorded at build time: pointing it at an
    empty folder, the FMU cannot import its package and fmi2Instantiate fails with a message
    naming the variable -- a clean failure (exit status 5), not a crash."""
    with tempfile.TemporaryDirectory() as empty:
        with pytest.raises(AssertionError, match="exited with status 5") as info:
            run_c_host(host_fmus["FittedIceResistance"], {}, {"hull.vx": 1.0}, 1, 0.1,
                       env={**CLEAN_ENVIRONMENT, ENVIRONMENT_VARIABLE: empty})
    assert ENVIRONMENT_VARIABLE in str(info.value)


def test_a_percent_sign_in_a_logged_message_reaches_the_host_as_typed(host_fmus, capfd):
    """FMI loggers take the message as a printf format (the C host's and fmpy's do), and
    pythonfmu hands the slave's text over as that format: a file name with '%d-%s-%n' typed
    by the user read garbage in fmpy ('3-') and segfaulted the C host.  Now both show it as
    typed, and the C host's run ends at the failed instance's first doStep (fmi2Discard: its
    exit status 12)."""
    name = "/no/such/%d-%s-%n.csv"
    errors: list[str] = []
    with pytest.raises(AssertionError, match="exited with status 12"):
        run_c_host(host_fmus["OpenWaterResistance"], {"curve_csv": name}, {"hull.vx": 1.0}, 1,
                   0.1, stderr=errors)
    logged = [line for line in errors[0].splitlines() if line.startswith("[c_host] status 3")]
    assert logged and f"file '{name}' does not exist" in logged[0]
    md = read_model_description(str(host_fmus["OpenWaterResistance"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(host_fmus["OpenWaterResistance"])),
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


def test_hydrostatics_fmu_writes_nothing_outside_its_folder(host_fmus, tmp_path):
    """A fresh process with an empty home and cache folder: the FMU reads its bundled table
    and leaves both empty (before issue 18 it wrote a 364 kB table to ~/.cache)."""
    home, cache = tmp_path / "home", tmp_path / "cache"
    home.mkdir()
    cache.mkdir()
    out = run_c_host(host_fmus["Hydrostatics"], {}, {"hull.z": -0.12}, 2, 0.1,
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


def test_ship_system_in_libcosim_at_h_0_1_is_stable_and_matches_monolithic(host_fmus):
    """libcosim steps every FMU from the same communication point (Jacobi); the force
    elements' input extrapolation removes the one-step force lag that made heave limit-cycle
    (0.65 m) at h = 0.1 s.  Reference: the monolithic Gauss-Seidel run at h = 0.01 s."""
    from models.system import assemble_ship_system
    from models.propeller import self_propulsion_rate_table9

    n = self_propulsion_rate_table9()
    system = assemble_ship_system({"hydrostatics", "level_ice", "propeller"}, {"n": n}, h=0.01)
    system.record(["ship.state.vx", "ship.state.z"])
    reference = system.run(30.0)
    time, vx, z = run_ship_in_libcosim(host_fmus, 0.1, 30.0, n)
    assert time[-1] == pytest.approx(30.0)
    assert all(math.isfinite(v) for v in vx + z)
    assert vx[-1] == pytest.approx(reference["ship.state.vx"][-1], rel=0.02)
    last_5s = z[-50:]
    assert max(last_5s) - min(last_5s) < 1e-3  # settled: no limit cycle in heave
    assert z[-1] == pytest.approx(reference["ship.state.z"][-1], abs=5e-3)
