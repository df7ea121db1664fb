"""The FMU hosts the tests drive (no test module imports another): the plain C host
(``tests/support/c_host/fmu_host.c``, compiled with the machine's ``cc``) in a clean environment
and fmpy in this process, both by the same protocol (:func:`run_c_host`, :func:`run_fmpy`), and
the ridge FMU driven step by step through fmpy (:class:`Ridge`)."""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Mapping, Sequence

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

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
    """Compile tests/support/c_host/fmu_host.c with ``cc`` once per process; return the
    executable."""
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


#: the ship_small ridge FMU driven by :class:`Ridge`: the scene's initial CG state, a
#: communication step, the outputs read
X0, Y0, Z0, VX = -2.30, 0.60, -0.12, 0.37  # the scene's initial CG state
H = 0.004  # s: a communication step of ~23 DEM steps
OUTPUTS = ["force.fx", "force.fz", "force.my", "force_end.fx", "force_end.fz", "touching_pairs",
           "max_overlap_fraction", "dem_steps", "dem_kinetic_energy", "dem_dt"]


class Ridge:
    """One instance of the ridge FMU driven through fmpy's FMI 2.0 API, the hull moving along
    x at VX (ship state at the step end: the default 'hermite' motion)."""

    def __init__(self, path, name="ridge", unzip=None, parameters=None, x0=X0):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.dir = unzip or extract(str(path))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        for key, value in (parameters or {}).items():
            if isinstance(value, str):
                self.fmu.setString([self.vr[key]], [value])
            else:
                self.fmu.setInteger([self.vr[key]], [int(value)])
        self.fmu.enterInitializationMode()
        self.set_state(x0)
        self.fmu.exitInitializationMode()
        self.t = 0.0

    def set_state(self, x, vx=VX):
        names = ["hull.x", "hull.y", "hull.z", "hull.vx"]
        self.fmu.setReal([self.vr[n] for n in names], [x, Y0, Z0, vx])

    def step(self, x):
        self.set_state(x)
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=H)
        self.t += H

    def outputs(self):
        return self.fmu.getReal([self.vr[n] for n in OUTPUTS])

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
