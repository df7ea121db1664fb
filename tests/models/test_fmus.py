"""FMI 2.0 co-simulation FMUs of the ship components (models.fmu_adapter, ridge fmus).

Each catalog component is built into an FMU, validated with fmpy, and run through FMI side by
side with the plain Python component: the FMU is a thin shell, so for the same parameters and
input sequence its outputs must equal the component's bit for bit.  The LinearSpringDamper
FMU is also checked against its closed-form wrench, and one FMU is stepped in libcosim (OSP).
"""
from __future__ import annotations

import math
import zipfile

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from models.fmu_adapter import (adapter_parameters, base_unit_exponents, build_fmu, fmu_names,
                                load_component)
from models.fmu_catalog import SHIP_COMPONENTS

COMPONENT_IDS = [fmu_names(path).model_identifier for path in SHIP_COMPONENTS]

# Non-default, in-range parameters per component: the FMU must apply them exactly as the
# component does, and they must change the outputs (otherwise the check would be vacuous).
PARAMETER_OVERRIDES = {
    "LinearSpringDamper": {"stiffness_x": 2.0e4, "damping_x": 3.0e3, "stiffness_pitch": 5.0e5,
                           "damping_wy": 1.0e4, "anchor_z": -0.5},
    "Propeller": {"diameter": 0.3, "blades": 5, "pitch_ratio": 1.1},
    "ShipRigidBody": {"mass": 1.5e3, "heave_damping": 2.0e3, "free_pitch": False},
    "Hydrostatics": {"rho_water": 1025.0},
    "LevelIceResistance": {"ice_thickness": 0.05, "friction": 0.15},
    "FittedIceResistance": {"slope": 300.0, "intercept": 100.0},
    "OpenWaterResistance": {"form_factor": 0.3},
}

#: Start values the build sets instead of the Parameter default (a file in the FMU's resources).
BUILD_TIME_STARTS = {"Hydrostatics": {"table_file": "hydrostatics_table9.npz"}}

_AMPLITUDE_BY_UNIT = {"N": 2.0e4, "N.m": 5.0e4, "m": 0.2, "rad": 0.02, "m/s": 0.3,
                      "rad/s": 0.02, "m/s2": 0.1, "rad/s2": 0.01, "1/s": 1.0}
_OFFSET_BY_SIGNAL = {"vx": 1.5, "n": 6.0}  # a ship going ahead with a turning propeller


def input_sequence(component_cls, n_steps: int) -> list[dict[str, float]]:
    """Deterministic, smoothly varying, physically plausible inputs (one dict per step)."""
    sequence = []
    for k in range(n_steps):
        values = {}
        for i, (name, var) in enumerate(component_cls.signals("input")):
            amplitude = _AMPLITUDE_BY_UNIT.get(var.unit, 0.05)
            offset = _OFFSET_BY_SIGNAL.get(name.split(".")[-1], float(var.start))
            values[name] = offset + amplitude * math.sin(0.7 * k + 1.3 * i + 0.4)
        sequence.append(values)
    return sequence


@pytest.fixture(scope="module")
def fmu_dir(ship_component_fmus):
    """The folder of the session's component FMUs (tests/conftest.py), read only."""
    (folder,) = {path.parent for path in ship_component_fmus.values()}
    return folder


class FmuRun:
    """One FMU instance driven through fmpy's low-level FMI 2.0 API."""

    def __init__(self, fmu_path, instance_name="instance", extract_dir=None):
        self.md = read_model_description(str(fmu_path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.dir = extract_dir or extract(str(fmu_path))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self.fmu.instantiate(loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)

    def set(self, values: dict):
        for name, value in values.items():
            kind = self.variables[name].type
            vr = [self.vr[name]]
            if kind == "Real":
                self.fmu.setReal(vr, [float(value)])
            elif kind == "Integer":
                self.fmu.setInteger(vr, [int(value)])
            elif kind == "Boolean":
                self.fmu.setBoolean(vr, [bool(value)])
            else:
                self.fmu.setString(vr, [str(value)])

    def get(self, names):
        return dict(zip(names, self.fmu.getReal([self.vr[n] for n in names])))

    def initialize(self, parameters=None, inputs=None):
        self.set(parameters or {})
        self.fmu.enterInitializationMode()
        self.set(inputs or {})
        self.fmu.exitInitializationMode()

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def run_plain(component_cls, parameters, sequence, dt):
    component = component_cls(**parameters)
    for name, value in sequence[0].items():
        component[name] = value
    component.initialize(0.0)
    rows = [({n: component[n] for n in component_cls.output_names()}, True)]
    for k, inputs in enumerate(sequence[1:]):
        for name, value in inputs.items():
            component[name] = value
        ok = component.step(k * dt, dt)
        rows.append(({n: component[n] for n in component_cls.output_names()}, ok))
        if not ok:
            break
    return rows


def run_fmu(fmu_path, component_cls, parameters, sequence, dt, name="x"):
    run = FmuRun(fmu_path, name)
    outputs = component_cls.output_names()
    try:
        run.initialize(parameters, sequence[0])
        rows = [(run.get(outputs), True)]
        for k, inputs in enumerate(sequence[1:]):
            run.set(inputs)
            try:
                run.fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
                ok = True
            except FMICallException as exc:
                assert exc.status == 2, f"expected fmi2Discard, got status {exc.status}"
                ok = False
            rows.append((run.get(outputs), ok))
            if not ok:
                break
    finally:
        run.close()
    return rows


# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("component_path", SHIP_COMPONENTS, ids=COMPONENT_IDS)
def test_fmu_builds_and_validates(fmu_dir, component_path):
    names = fmu_names(component_path)
    path = fmu_dir / names.fmu_file
    assert validate_fmu(str(path)) == []
    with zipfile.ZipFile(path) as archive:
        files = set(archive.namelist())
        script = archive.read(f"resources/{names.module}.py").decode()
    assert "binaries/linux64/" + names.model_identifier + ".so" in files
    assert f'component_path = "{component_path}"' in script
    assert not any(f.startswith("resources/models/") for f in files), "models must not be embedded"


@pytest.mark.parametrize("component_path", SHIP_COMPONENTS, ids=COMPONENT_IDS)
def test_model_description_mirrors_component(fmu_dir, component_path):
    cls = load_component(component_path)
    md = read_model_description(str(fmu_dir / fmu_names(component_path).fmu_file))
    variables = {v.name: v for v in md.modelVariables}
    expected = {n: ("input", var) for n, var in cls.signals("input")}
    expected.update({n: ("output", var) for n, var in cls.signals("output")})
    expected.update({p.name: ("parameter", p) for p in cls.parameters + adapter_parameters(cls)})
    assert set(variables) == set(expected)
    unit_names = {u.name for u in md.unitDefinitions}
    for name, (causality, spec) in expected.items():
        v = variables[name]
        assert v.causality == causality
        if causality == "input":
            assert (v.type, v.variability, float(v.start)) == ("Real", "continuous", spec.start)
        elif causality == "output":
            assert (v.type, v.variability, v.initial, v.start) == ("Real", "continuous", "calculated", None)
        else:
            assert (v.variability, v.initial) == ("fixed", "exact")
            assert v.type == {float: "Real", int: "Integer", bool: "Boolean", str: "String"}[spec.type]
            start = {"Real": float, "Integer": int, "Boolean": lambda s: s in (True, "true", "1"),
                     "String": str}[v.type](v.start)
            # the FMU's start values are the Parameter defaults, except where the build puts a
            # file into the FMU's resources (the hydrostatic table, issue 18)
            assert start == BUILD_TIME_STARTS.get(cls.__name__, {}).get(name, spec.default)
        if v.type == "Real":
            assert (v.unit or "") == spec.unit
            if spec.unit:
                assert spec.unit in unit_names
    assert {u.variable.name for u in md.initialUnknowns} == set(cls.output_names())


def test_base_unit_exponents_against_si_definitions():
    assert base_unit_exponents("N.m") == {"kg": 1, "m": 2, "s": -2}
    assert base_unit_exponents("N.m.s/rad") == {"kg": 1, "m": 2, "s": -1, "rad": -1}
    assert base_unit_exponents("m/s2") == {"m": 1, "s": -2}
    assert base_unit_exponents("kg/m3") == {"kg": 1, "m": -3}
    assert base_unit_exponents("1/s") == {"s": -1}
    assert base_unit_exponents("1") == {}
    assert base_unit_exponents("furlong") is None


@pytest.mark.parametrize("component_path", SHIP_COMPONENTS, ids=COMPONENT_IDS)
def test_fmu_outputs_equal_component_outputs(fmu_dir, component_path):
    cls = load_component(component_path)
    parameters = PARAMETER_OVERRIDES.get(cls.__name__, {})
    dt, n_steps = 0.05, 12
    sequence = input_sequence(cls, n_steps)
    plain = run_plain(cls, parameters, sequence, dt)
    # outputs after doStep for the inputs at the step's start, as the plain step gives them
    # (input extrapolation, issue 18, is checked in test_input_extrapolation_*)
    shell = {p.name: False for p in adapter_parameters(cls)}
    fmu = run_fmu(fmu_dir / fmu_names(component_path).fmu_file, cls, {**parameters, **shell},
                  sequence, dt)
    assert [ok for _, ok in fmu] == [ok for _, ok in plain]
    for (fmu_out, ok), (plain_out, _) in zip(fmu, plain):
        if ok:  # after a refused step the FMU keeps its last valid outputs
            assert fmu_out == plain_out  # same class, same floats: bit-identical
    if parameters:  # the overridden parameters really reach the component inside the FMU
        defaults = run_fmu(fmu_dir / fmu_names(component_path).fmu_file, cls, shell, sequence, dt, "d")
        assert any(a != b for (a, _), (b, _) in zip(defaults, fmu))


def test_spring_damper_fmu_matches_closed_form(fmu_dir):
    k, c, k_pitch, c_wy, z0 = 2.0e4, 3.0e3, 5.0e5, 1.0e4, -0.5
    run = FmuRun(fmu_dir / "LinearSpringDamper.fmu", "closed_form")
    try:
        run.initialize({"stiffness_x": k, "damping_x": c, "stiffness_z": k, "anchor_z": z0,
                        "stiffness_pitch": k_pitch, "damping_wy": c_wy},
                       {"body.x": 0.3, "body.vx": -1.2, "body.z": -0.1})
        assert run.get(["wrench.fx", "wrench.fz"]) == {"wrench.fx": -k * 0.3 + c * 1.2,
                                                      "wrench.fz": -k * (-0.1 - z0)}
        new_state = {"body.x": -0.05, "body.vx": 0.4, "body.pitch": 0.01, "body.wy": -0.2}
        run.set(new_state)
        run.fmu.doStep(0.0, 0.1)
        # after doStep(0, h): the wrench at t = h for the pose extrapolated with the velocities
        # (accelerations zero): x = -0.05 + 0.4 h, pitch = 0.01 - 0.2 h (input_extrapolation)
        out = run.get(["wrench.fx", "wrench.my", "wrench.fy", "wrench.mx"])
        assert out["wrench.fx"] == pytest.approx(-k * (-0.05 + 0.4 * 0.1) - c * 0.4, rel=1e-12)
        assert out["wrench.my"] == pytest.approx(-k_pitch * (0.01 - 0.2 * 0.1) + c_wy * 0.2, rel=1e-12)
        assert out["wrench.fy"] == 0.0 and out["wrench.mx"] == 0.0
        run.set(new_state)  # the master sets the inputs of t = h: direct feedthrough, exact
        out = run.get(["wrench.fx", "wrench.my"])
        assert out["wrench.fx"] == pytest.approx(k * 0.05 - c * 0.4, rel=1e-15)
        assert out["wrench.my"] == pytest.approx(-k_pitch * 0.01 + c_wy * 0.2, rel=1e-15)
    finally:
        run.close()


def test_spring_damper_boolean_parameter_releases_the_element(fmu_dir):
    run = FmuRun(fmu_dir / "LinearSpringDamper.fmu", "released")
    try:
        run.initialize({"stiffness_x": 1.0e4, "enabled": False}, {"body.x": 1.0})
        run.fmu.doStep(0.0, 0.1)
        assert run.get(["wrench.fx", "wrench.my"]) == {"wrench.fx": 0.0, "wrench.my": 0.0}
    finally:
        run.close()


def test_refused_step_gives_discard_and_keeps_last_outputs(fmu_dir, capsys):
    run = FmuRun(fmu_dir / "LinearSpringDamper.fmu", "discard")
    try:
        run.initialize({"stiffness_x": 100.0}, {"body.x": 0.5})
        run.fmu.doStep(0.0, 0.1)
        assert run.get(["wrench.fx"]) == {"wrench.fx": -50.0}
        run.set({"body.x": math.nan})
        with pytest.raises(FMICallException) as info:
            run.fmu.doStep(0.1, 0.1)
        assert info.value.status == 2  # fmi2Discard
        assert run.get(["wrench.fx"]) == {"wrench.fx": -50.0}
        assert "refused" in capsys.readouterr().out
    finally:
        run.close()


@pytest.mark.parametrize("component_path", SHIP_COMPONENTS, ids=COMPONENT_IDS)
def test_a_huge_communication_step_answers_at_once(fmu_dir, component_path):
    """The ship components take one step per doStep whatever h (no sub-steps; the ridge FMU,
    which sub-steps, has a DEM-step limit: tests/test_ridge_fmu.py): h = 1e6 s answers at
    once, fmi2OK or fmi2Discard."""
    import time

    cls = load_component(component_path)
    run = FmuRun(fmu_dir / fmu_names(component_path).fmu_file, "huge_h")
    try:
        run.initialize(PARAMETER_OVERRIDES.get(cls.__name__, {}), input_sequence(cls, 1)[0])
        start = time.perf_counter()
        try:
            run.fmu.doStep(0.0, 1e6)
        except FMICallException as exc:
            assert exc.status == 2
        assert time.perf_counter() - start < 1.0
    finally:
        run.close()


@pytest.mark.parametrize("component_path", SHIP_COMPONENTS, ids=COMPONENT_IDS)
def test_inputs_and_outputs_carry_their_physical_range(fmu_dir, component_path):
    """min/max on every signal with a physical range (issue 32: none had one): a CG speed at
    most 100 m/s (models.component.MAX_SPEED), the Tait-Bryan pitch in [-pi/2, pi/2], a
    propeller rate >= 0; unbounded signals (forces, positions) have none."""
    cls = load_component(component_path)
    root = _model_description_root(fmu_dir / fmu_names(component_path).fmu_file)
    scalars = {sv.get("name"): sv[0] for sv in root.find("ModelVariables")}
    bounded = 0
    for name, var in cls.signals():
        typed = scalars[name]
        for bound, attribute in ((var.low, "min"), (var.high, "max")):
            if math.isfinite(bound):
                assert float(typed.get(attribute)) == bound
                bounded += 1
            else:
                assert typed.get(attribute) is None
    ranges = {name: (var.low, var.high) for name, var in cls.signals()}
    for port in ("hull", "body", "state"):
        if f"{port}.vx" in ranges:
            assert ranges[f"{port}.vx"] == (-100.0, 100.0)
            assert ranges[f"{port}.pitch"] == (-math.pi / 2, math.pi / 2)
            assert ranges[f"{port}.x"] == (-math.inf, math.inf)
    if cls.__name__ == "Propeller":
        assert ranges["n"] == (0.0, math.inf)
    assert bounded > 0  # every catalog component has a rigid-body state port


def test_an_absurd_input_is_refused_naming_it(fmu_dir, capsys):
    """vx = 1e6 m/s into a force element: fmi2Discard at doStep with the input, its value and
    range in the log line, the outputs of the last valid step kept, fmi2Terminated false, and
    the step with a valid speed goes on (before issue 32: accepted, a force of a ship at 1e6
    m/s).  A force that would take the rigid body past 100 m/s is refused likewise."""
    from fmpy.fmi2 import fmi2Terminated

    run = FmuRun(fmu_dir / "FittedIceResistance.fmu", "absurd")
    try:
        run.initialize({}, {"hull.vx": 0.37})
        run.fmu.doStep(0.0, 0.05)
        before = run.get(["force.fx"])
        capsys.readouterr()
        run.set({"hull.vx": 1.0e6})
        _expect_discard(lambda: run.fmu.doStep(0.05, 0.05))
        printed = capsys.readouterr().out
        assert "hull.vx = 1000000.0 m/s outside its range [-100, 100]" in printed
        assert run.fmu.getBooleanStatus(fmi2Terminated) is False
        run.set({"hull.vx": 0.4})
        run.fmu.doStep(0.05, 0.05)
        assert run.get(["force.fx"]) != before
    finally:
        run.close()
    body = FmuRun(fmu_dir / "ShipRigidBody.fmu", "fast")
    try:
        body.initialize()
        body.set({"propeller.fx": 1.0e7})  # 1e7 N on 1.5 t for 0.05 s: ~300 m/s
        _expect_discard(lambda: body.fmu.doStep(0.0, 0.05))
        assert "beyond |v| <= 100 m/s" in capsys.readouterr().out
        assert body.fmu.getBooleanStatus(fmi2Terminated) is False
    finally:
        body.close()


def test_terminated_is_false_after_a_retryable_discard_and_cleared_by_the_retry(fmu_dir):
    """fmi2Terminated says whether the slave wants the simulation to end: false after a refused
    step a master may retry (the instance kept its state), false again after the successful
    retry; fmi2LastSuccessfulTime stays at the last accepted step.  (pythonfmu 0.7.0 alone sets
    it at the first fmi2Discard and never clears it.)"""
    from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated

    run = FmuRun(fmu_dir / "LinearSpringDamper.fmu", "retry")
    try:
        run.initialize({"stiffness_x": 100.0}, {"body.x": 0.5})
        run.fmu.doStep(0.0, 0.1)
        assert run.fmu.getBooleanStatus(fmi2Terminated) is False
        run.set({"body.x": math.nan})
        _expect_discard(lambda: run.fmu.doStep(0.1, 0.1))
        assert run.fmu.getBooleanStatus(fmi2Terminated) is False
        assert run.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(0.1)
        run.set({"body.x": 0.25})
        run.fmu.doStep(0.1, 0.1)  # the retry
        assert run.fmu.getBooleanStatus(fmi2Terminated) is False
        assert run.get(["wrench.fx"]) == {"wrench.fx": -25.0}
    finally:
        run.close()


def test_terminated_is_true_when_the_instance_cannot_go_on(fmu_dir, capsys):
    from fmpy.fmi2 import fmi2Terminated

    run = FmuRun(fmu_dir / "LinearSpringDamper.fmu", "failed")
    try:
        run.initialize({"stiffness_x": -1.0}, {"body.x": 1.0})  # out of range: a failed instance
        _expect_discard(lambda: run.fmu.doStep(0.0, 0.1))
        assert run.fmu.getBooleanStatus(fmi2Terminated) is True
    finally:
        run.close()


def _assert_failed_instance(run, capsys, reason):
    """A failed instance logs the reason as an error, discards every step, outputs NaN."""
    printed = capsys.readouterr().out
    assert "[ERROR]" in printed and reason in printed
    with pytest.raises(FMICallException) as info:
        run.fmu.doStep(0.0, 0.1)
    assert info.value.status == 2  # fmi2Discard (fmi2Terminated true, see above)
    assert reason in capsys.readouterr().out
    assert math.isnan(run.get(["wrench.fx"])["wrench.fx"])


def test_out_of_range_parameter_fails_the_instance_with_reason(fmu_dir, capsys):
    run = FmuRun(fmu_dir / "LinearSpringDamper.fmu", "bad_parameter")
    try:
        run.initialize({"stiffness_x": -1.0}, {"body.x": 1.0})
        _assert_failed_instance(run, capsys, "'stiffness_x' [N/m] = -1.0 is outside the allowed range")
    finally:
        run.close()


def test_parameter_change_after_initialisation_fails_the_instance(fmu_dir, capsys):
    run = FmuRun(fmu_dir / "LinearSpringDamper.fmu", "late_parameter")
    try:
        run.initialize({"stiffness_x": 10.0}, {"body.x": 1.0})
        run.fmu.doStep(0.0, 0.1)
        assert run.get(["wrench.fx"]) == {"wrench.fx": -10.0}
        run.set({"stiffness_x": 20.0})
        _assert_failed_instance(run, capsys, "cannot be changed after initialisation")
    finally:
        run.close()


def test_initialisation_error_of_the_component_fails_the_instance(fmu_dir, capsys):
    run = FmuRun(fmu_dir / "LinearSpringDamper.fmu", "nan_at_start")
    try:
        run.initialize({}, {"body.z": math.inf})
        _assert_failed_instance(run, capsys, "initialisation failed")
    finally:
        run.close()


def test_several_instances_of_one_fmu_in_one_process(fmu_dir):
    """pythonfmu 0.7.0 drops a reference to the script globals per instantiation; the
    adapter compensates (hold_script_globals). Without it the second instance segfaults."""
    path = fmu_dir / "LinearSpringDamper.fmu"
    directory = extract(str(path))
    runs = [FmuRun(path, f"spring{i}", directory) for i in range(4)]
    try:
        for i, run in enumerate(runs):
            run.initialize({"stiffness_x": 10.0 * (i + 1)}, {"body.x": 1.0})
        for run in runs:
            run.fmu.doStep(0.0, 0.1)
        assert [r.get(["wrench.fx"])["wrench.fx"] for r in runs] == [-10.0, -20.0, -30.0, -40.0]
    finally:
        for run in runs:
            run.close()
    again = FmuRun(path, "after_free", directory)
    again.close()


def test_fmu_runs_in_libcosim(fmu_dir):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    from models.spring_damper import LinearSpringDamper

    path = fmu_dir / "LinearSpringDamper.fmu"
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    execution = CosimExecution.from_step_size(int(0.1e9))  # ns
    slave = execution.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name="spring"))
    assert execution.real_initial_value(slave, vr["stiffness_x"], 2.0e4)
    assert execution.real_initial_value(slave, vr["damping_x"], 3.0e3)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    manipulator = CosimManipulator.create_override()
    execution.add_manipulator(manipulator)
    assert manipulator.slave_real_values(slave, [vr["body.x"], vr["body.vx"]], [0.25, 1.5])
    assert execution.step()
    fx = observer.last_real_values(slave, [vr["wrench.fx"]])[0]

    # the output after the step is the wrench at t = 0.1 s for the pose extrapolated with the
    # velocity input (input_extrapolation, issue 18): x = 0.25 + 1.5 * 0.1
    plain = LinearSpringDamper(stiffness_x=2.0e4, damping_x=3.0e3)
    plain.set_inputs(body__x=0.25 + 1.5 * 0.1, body__vx=1.5)
    plain.initialize(0.0)
    assert plain.step(0.0, 0.1)
    assert fx == plain["wrench.fx"] == pytest.approx(-2.0e4 * 0.4 - 3.0e3 * 1.5, rel=1e-15)


def test_ridge_fmus_command_builds_validates_and_reports(tmp_path, capsys):
    from ridge_cli.cmd_fmus import run
    import argparse

    out = tmp_path / "fmus"
    status = run(argparse.Namespace(output=str(out), only=None, no_progress=True))
    printed = capsys.readouterr().out
    assert status == 0
    for name in COMPONENT_IDS:
        assert (out / f"{name}.fmu").is_file()
        assert name in printed
    assert f"{len(COMPONENT_IDS)} FMU(s), 0 with problems" in printed
    assert not [p for p in out.iterdir() if p.name.startswith(".")], "no temp files left behind"


def test_ridge_fmus_rejects_unknown_component_and_file_as_output(tmp_path):
    import argparse

    from ridge_cli.cmd_fmus import run
    from ridge_cli.main import CliError

    with pytest.raises(CliError, match="--only"):
        run(argparse.Namespace(output=str(tmp_path), only=["NoSuchThing"], no_progress=True))
    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(CliError, match="not a directory"):
        run(argparse.Namespace(output=str(target), only=None, no_progress=True))


def test_bad_component_path_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="component_path"):
        build_fmu("models.spring_damper.LinearSpringDamper", tmp_path)
    with pytest.raises(ValueError, match="Component subclass"):
        build_fmu("models.component:Port", tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_string_parameter_reaches_the_component(fmu_dir, tmp_path):
    """OpenWaterResistance's curve_csv (FMI String): R(|v|) by linear interpolation, sign by
    tanh(v/v_eps) (= 1 to 1e-15 at these speeds), fx = -R."""
    curve = tmp_path / "curve.csv"
    curve.write_text("v,R\n0.0,0.0\n1.0,100.0\n3.0,900.0\n")
    run = FmuRun(fmu_dir / "OpenWaterResistance.fmu", "curve")
    try:
        run.initialize({"curve_csv": str(curve)}, {"hull.vx": 2.0})
        run.fmu.doStep(0.0, 0.1)
        assert run.get(["force.fx"])["force.fx"] == pytest.approx(-500.0, rel=1e-14)
    finally:
        run.close()


def test_failed_build_leaves_the_previous_fmu_and_no_temp_file(tmp_path, monkeypatch):
    from pythonfmu.builder import FmuBuilder

    good = build_fmu("models.spring_damper:LinearSpringDamper", tmp_path)
    content = good.read_bytes()

    def broken_build(script_file, dest=".", **kwargs):
        open(dest, "wb").write(b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(FmuBuilder, "build_FMU", staticmethod(broken_build))
    with pytest.raises(RuntimeError, match="disk full"):
        build_fmu("models.spring_damper:LinearSpringDamper", tmp_path)
    assert good.read_bytes() == content
    assert [p.name for p in tmp_path.iterdir()] == [good.name]


def test_build_all_fmus_reports_each_and_refuses_duplicate_names(tmp_path):
    from models.fmu_adapter import build_all_fmus

    built = []
    paths = build_all_fmus(tmp_path, ["models.spring_damper:LinearSpringDamper"],
                           on_built=lambda component, path: built.append((component, path)))
    assert paths == [tmp_path / "LinearSpringDamper.fmu"]
    assert built == [("models.spring_damper:LinearSpringDamper", paths[0])]
    with pytest.raises(ValueError, match="unique"):
        build_all_fmus(tmp_path / "dup", ["models.spring_damper:LinearSpringDamper"] * 2)
    assert not (tmp_path / "dup").exists()


# ------------------------------------------------------------------------------------------
# issue 18: conventions, feedthrough, FMU state, errors a master can handle
def _model_description_root(path):
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(path) as archive:
        return ET.fromstring(archive.read("modelDescription.xml"))


def test_two_builds_have_the_same_guid_and_pinned_builds_are_byte_identical(tmp_path, monkeypatch):
    for component in ("models.spring_damper:LinearSpringDamper", "models.hydrostatics:Hydrostatics"):
        first = build_fmu(component, tmp_path / "a")
        second = build_fmu(component, tmp_path / "b")
        assert read_model_description(str(first)).guid == read_model_description(str(second)).guid
        monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
        pinned = [build_fmu(component, tmp_path / d).read_bytes() for d in ("c", "d")]
        monkeypatch.delenv("SOURCE_DATE_EPOCH")
        assert pinned[0] == pinned[1]
        root = _model_description_root(tmp_path / "c" / first.name)
        assert root.get("generationDateAndTime") == "2023-11-14T22:13:20Z"
    other = build_fmu("models.spring_damper:LinearSpringDamper", tmp_path / "e",
                      parameter_defaults={"stiffness_x": 5.0})
    assert (read_model_description(str(other)).guid
            != read_model_description(str(tmp_path / "a" / "LinearSpringDamper.fmu")).guid)


@pytest.mark.parametrize("component_path", SHIP_COMPONENTS, ids=COMPONENT_IDS)
def test_ranges_default_experiment_and_capabilities(fmu_dir, component_path):
    cls = load_component(component_path)
    root = _model_description_root(fmu_dir / fmu_names(component_path).fmu_file)
    experiment = root.find("DefaultExperiment")
    assert experiment is not None and float(experiment.get("stepSize")) > 0
    cosim = root.find("CoSimulation")
    assert cosim.get("canGetAndSetFMUstate") == "true" == cosim.get("canSerializeFMUstate")
    scalars = {sv.get("name"): sv[0] for sv in root.find("ModelVariables")}
    ranged = 0
    for par in cls.parameters:
        typed = scalars[par.name]
        for bound, attribute in ((par.low, "min"), (par.high, "max")):
            if par.type in (float, int) and math.isfinite(bound):
                assert float(typed.get(attribute)) == bound
                ranged += 1
            else:
                assert typed.get(attribute) is None
    assert ranged > 0


@pytest.mark.parametrize("component_path", SHIP_COMPONENTS, ids=COMPONENT_IDS)
def test_model_structure_dependencies_are_declared_and_truthful(fmu_dir, component_path):
    """Declared dependencies = Component.output_dependencies(); and measured: changing one
    input and reading the outputs without doStep changes only outputs that declare it, and
    every declared input changes some output.  No force element depends on its hull's
    accelerations (issue 32: each declared all 18 inputs, so with the rigid body's
    accelerations depending on the forces a host saw an algebraic loop)."""
    cls = load_component(component_path)
    path = fmu_dir / fmu_names(component_path).fmu_file
    md = read_model_description(str(path))
    declared = {u.variable.name: {d.name for d in (u.dependencies or [])} for u in md.outputs}
    assert declared == {k: set(v) for k, v in cls.output_dependencies().items()}
    if not getattr(cls, "owns_state", False):
        accelerations = {"ax", "ay", "az", "alpha_x", "alpha_y", "alpha_z"}
        assert not {d for deps in declared.values() for d in deps
                    if d.split(".")[-1] in accelerations}
    for unknown in md.outputs:  # "" (no dependencies) is written, not left out (= all inputs)
        assert unknown.dependencies is not None
    sequence = input_sequence(cls, 2)
    outputs = cls.output_names()
    run = FmuRun(path, "structure")
    # parameters under which every declared input acts (a spring on every axis, pitch free)
    active = {"LinearSpringDamper": {f"{kind}_{axis}": 1.0e3 for kind, axes in (
                  ("stiffness", ("x", "y", "z", "roll", "pitch", "yaw")),
                  ("damping", ("x", "y", "z", "wx", "wy", "wz"))) for axis in axes},
              "ShipRigidBody": {}}
    try:
        run.initialize(active.get(cls.__name__, PARAMETER_OVERRIDES.get(cls.__name__, {})),
                       sequence[0])
        base = run.get(outputs)
        changed_by = {}
        for name in cls.input_names():
            run.set({name: sequence[0][name] + 0.01 * (1.0 + abs(sequence[0][name]))})
            after = run.get(outputs)
            changed_by[name] = {o for o in outputs if after[o] != base[o]}
            run.set({name: sequence[0][name]})
            assert run.get(outputs) == base
        for name, changed in changed_by.items():
            assert all(name in declared[o] for o in changed), (name, changed)
        assert any(changed_by.values())  # the check is not vacuous: some output responds
        idle = sorted({d for deps in declared.values() for d in deps} - {
            name for name, changed in changed_by.items() if changed})
        assert not idle, f"declared but changing no output: {idle}"
    finally:
        run.close()


def test_the_ship_system_has_no_algebraic_loop():
    """The dependency graph a host builds from the FMUs' ModelStructure and the ship system's
    connections (rigid body state.* -> each element's hull.*, the element's force.* -> the rigid
    body's <element>.*) is acyclic: the rigid body's accelerations depend on the forces, the
    forces on the pose and velocity only (issue 32: OMSimulator iterated a loop every step)."""
    from models.hydrostatics import Hydrostatics
    from models.level_ice import FittedIceResistance
    from models.open_water import OpenWaterResistance
    from models.propeller import Propeller
    from models.rigid_body import ShipRigidBody

    elements = {"hydrostatics": Hydrostatics, "level_ice": FittedIceResistance,
                "propeller": Propeller, "open_water": OpenWaterResistance}
    edges: dict[str, set[str]] = {}  # variable -> the variables it depends on now
    for output, inputs in ShipRigidBody.output_dependencies().items():
        edges[f"ship.{output}"] = {f"ship.{i}" for i in inputs}
    for instance, cls in elements.items():
        for output, inputs in cls.output_dependencies().items():
            edges[f"{instance}.{output}"] = {f"{instance}.{i}" for i in inputs}
        for name in cls.input_names():
            if name.startswith("hull."):
                edges[f"{instance}.{name}"] = {f"ship.state.{name[5:]}"}
        for name in cls.output_names():
            if name.startswith("force."):
                edges.setdefault(f"ship.{instance}.{name[6:]}", set()).add(f"{instance}.{name}")
    done, active = set(), set()

    def visit(node, path):
        assert node not in active, f"algebraic loop: {' <- '.join(path + [node])}"
        if node in done:
            return
        active.add(node)
        for child in edges.get(node, ()):
            visit(child, path + [node])
        active.discard(node)
        done.add(node)

    for node in list(edges):
        visit(node, [])
    assert edges["ship.state.ax"] and edges["propeller.force.fx"]  # the graph is not empty


def test_feedthrough_gives_the_closed_form_without_a_step(fmu_dir):
    """Set an input, read the output, no doStep: the closed form of that input."""
    import numpy as np

    slope, intercept, v_eps = 300.0, 100.0, 0.01
    ice = FmuRun(fmu_dir / "FittedIceResistance.fmu", "ice")
    try:
        ice.initialize({"slope": slope, "intercept": intercept}, {"hull.vx": 1.0})
        for v in (0.37, -0.2, 0.004):
            ice.set({"hull.vx": v})
            assert ice.get(["force.fx"])["force.fx"] == pytest.approx(
                -(slope * abs(v) + intercept) * np.tanh(v / v_eps), rel=1e-14)
    finally:
        ice.close()
    m, g = 1500.0, 9.81
    body = FmuRun(fmu_dir / "ShipRigidBody.fmu", "body")
    try:
        body.initialize({"mass": m, "added_mass_surge": 100.0, "added_mass_heave": 0.0})
        body.set({"hydrostatics.fz": 20000.0, "propeller.fx": 320.0, "level_ice.fx": -80.0})
        out = body.get(["state.az", "state.ax", "state.z", "state.vx"])
        assert out["state.az"] == pytest.approx((20000.0 - m * g) / m, rel=1e-14)
        assert out["state.ax"] == pytest.approx(240.0 / (m + 100.0), rel=1e-14)
        assert (out["state.z"], out["state.vx"]) == (-0.12, 0.37)  # state outputs do not move
    finally:
        body.close()


def test_input_extrapolation_outputs_the_end_of_step_value(fmu_dir):
    """After doStep(t, h) a force element outputs its value for the body state at t + h
    extrapolated from the inputs at t: x + v h + a h^2 / 2, v + a h (closed form, spring)."""
    k, c, h = 1.0e4, 2.0e3, 0.1
    run = FmuRun(fmu_dir / "LinearSpringDamper.fmu", "extrapolation")
    try:
        run.initialize({"stiffness_z": k, "damping_z": c},
                       {"body.z": 0.2, "body.vz": -0.5, "body.az": 3.0})
        run.fmu.doStep(0.0, h)
        z, vz = 0.2 - 0.5 * h + 0.5 * 3.0 * h * h, -0.5 + 3.0 * h
        assert run.get(["wrench.fz"])["wrench.fz"] == pytest.approx(-k * z - c * vz, rel=1e-13)
    finally:
        run.close()


def _outputs_over(run, cls, sequence, start, dt):
    rows = []
    for k, inputs in enumerate(sequence):
        run.set(inputs)
        run.fmu.doStep(start + k * dt, dt)
        rows.append(run.get(cls.output_names()))
    return rows


@pytest.mark.parametrize("component_path", SHIP_COMPONENTS, ids=COMPONENT_IDS)
def test_fmu_state_round_trip_is_bit_identical(fmu_dir, component_path):
    """get/set and serialize/deserialize FMU state: redoing the steps from a restored state
    (in the same instance and in a fresh one) repeats the outputs bit for bit."""
    import io

    import numpy as np

    cls = load_component(component_path)
    path = fmu_dir / fmu_names(component_path).fmu_file
    dt = 0.05
    sequence = input_sequence(cls, 9)
    parameters = PARAMETER_OVERRIDES.get(cls.__name__, {})
    directory = extract(str(path))
    run = FmuRun(path, "original", directory)
    fresh = FmuRun(path, "fresh", directory)
    try:
        run.initialize(parameters, sequence[0])
        _outputs_over(run, cls, sequence[1:5], 0.0, dt)
        state = run.fmu.getFMUstate()
        serialized = run.fmu.serializeFMUstate(state)
        with np.load(io.BytesIO(bytes(serialized)), allow_pickle=False) as archive:
            assert "s.time" in archive.files  # a plain numpy archive, no pickle
        first = _outputs_over(run, cls, sequence[5:], 4 * dt, dt)
        run.fmu.setFMUstate(state)
        again = _outputs_over(run, cls, sequence[5:], 4 * dt, dt)
        fresh.fmu.setFMUstate(fresh.fmu.deSerializeFMUstate(serialized))
        restored = _outputs_over(fresh, cls, sequence[5:], 4 * dt, dt)
        run.fmu.freeFMUstate(state)
        assert first == again == restored
        assert len({tuple(r.values()) for r in first}) > 1  # the outputs do change
    finally:
        run.close()
        fresh.close()


BAD_INPUT_CASES = ("nan_input", "inf_input", "huge_input", "nan_input_at_init",
                   "huge_input_at_init", "nan_parameter", "inf_parameter",
                   "huge_parameter", "out_of_range_parameter", "zero_step", "negative_step",
                   "nan_step", "time_backwards", "garbage_state", "truncated_state",
                   "state_of_another_fmu")


def _first_float_parameter(cls, bounded=False):
    return next(p for p in cls.parameters if p.type is float
                and (not bounded or math.isfinite(p.low) or math.isfinite(p.high)))


def _expect_discard(call):
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status == 2  # fmi2Discard


def _expect_error(call):
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status == 3  # fmi2Error


@pytest.mark.parametrize("case", BAD_INPUT_CASES)
@pytest.mark.parametrize("component_path", SHIP_COMPONENTS, ids=COMPONENT_IDS)
def test_bad_input_leaves_a_usable_or_clearly_failed_instance(fmu_dir, component_path, case,
                                                              capsys):
    """Each bad input is answered without a crash and with a log line; afterwards the
    instance either continues exactly as an instance that never saw the bad input (usable:
    the refused call changed nothing) or is clearly failed (every doStep fmi2Discard with the
    cause logged, outputs NaN)."""
    cls = load_component(component_path)
    path = fmu_dir / fmu_names(component_path).fmu_file
    dt, n_valid = 0.05, 2
    sequence = input_sequence(cls, 6)
    parameters = dict(PARAMETER_OVERRIDES.get(cls.__name__, {}))
    outputs = cls.output_names()
    reference = run_fmu(path, cls, parameters, sequence, dt, "reference")
    capsys.readouterr()

    if case.endswith("_at_init"):  # non-finite initial outputs fail initialisation, with cause
        bad = math.nan if case.startswith("nan") else 1e308
        run = FmuRun(path, case)
        try:
            run.initialize(parameters, {name: bad for name in cls.input_names()})
            printed = capsys.readouterr().out
            values = run.get(outputs)
            if "[ERROR]" in printed:
                assert "initialisation failed" in printed
                _expect_discard(lambda: run.fmu.doStep(0.0, dt))
                assert all(math.isnan(v) for v in values.values())
            else:  # 1e308 that gives finite outputs (a hull lifted far out of the water)
                assert case == "huge_input_at_init"
                assert all(math.isfinite(v) for v in values.values())
        finally:
            run.close()
        return

    if case.endswith("_parameter"):
        par = _first_float_parameter(cls, bounded=case == "out_of_range_parameter")
        value = {"nan_parameter": math.nan, "inf_parameter": math.inf, "huge_parameter": 1e308,
                 "out_of_range_parameter": (par.high + 1.0 if math.isfinite(par.high)
                                            else par.low - 1.0)}[case]
        run = FmuRun(path, case)
        try:
            run.initialize({**parameters, par.name: value}, sequence[0])
            printed = capsys.readouterr().out
            if "[ERROR]" in printed:  # clearly failed, with the cause
                assert par.name in printed or "initialisation failed" in printed
                _expect_discard(lambda: run.fmu.doStep(0.0, dt))
                assert "failed earlier" in capsys.readouterr().out
                assert all(math.isnan(v) for v in run.get(outputs).values())
            else:  # 1e308 inside an unbounded range: accepted, and the instance works
                assert case == "huge_parameter" and par.high == math.inf
                assert all(math.isfinite(v) for v in run.get(outputs).values())
                run.set(sequence[1])
                try:
                    run.fmu.doStep(0.0, dt)
                except FMICallException as exc:
                    assert exc.status == 2 and "refused" in capsys.readouterr().out
                assert all(math.isfinite(v) for v in run.get(outputs).values())
        finally:
            run.close()
        return

    run = FmuRun(path, case)
    try:
        run.initialize(parameters, sequence[0])
        for k in range(n_valid):
            run.set(sequence[k + 1])
            run.fmu.doStep(k * dt, dt)
        t = n_valid * dt
        assert run.get(outputs) == reference[n_valid][0]
        capsys.readouterr()
        accepted = False
        if case in ("nan_input", "inf_input", "huge_input"):
            bad = {"nan_input": math.nan, "inf_input": math.inf, "huge_input": 1e308}[case]
            run.set({name: bad for name in cls.input_names()})
            try:
                run.fmu.doStep(t, dt)
                accepted = True
            except FMICallException as exc:
                assert exc.status == 2
        elif case.endswith("_step"):
            h = {"zero_step": 0.0, "negative_step": -dt, "nan_step": math.nan}[case]
            _expect_discard(lambda: run.fmu.doStep(t, h))
        elif case == "time_backwards":
            _expect_discard(lambda: run.fmu.doStep(t - dt, dt))
        elif case == "garbage_state":  # fmi2Error (before issue 32: OK, and "ignored" later)
            _expect_error(lambda: run.fmu.deSerializeFMUstate(b"not a state" * 3))
        elif case == "truncated_state":
            state = run.fmu.getFMUstate()
            blob = run.fmu.serializeFMUstate(state)
            run.fmu.freeFMUstate(state)
            _expect_error(lambda: run.fmu.deSerializeFMUstate(blob[: len(blob) // 2]))
        elif case == "state_of_another_fmu":  # its bytes and its state itself: fmi2Error both
            other_path = "LinearSpringDamper" if cls.__name__ != "LinearSpringDamper" else "Propeller"
            other = FmuRun(fmu_dir / f"{other_path}.fmu", "other")
            try:
                other.initialize()
                state = other.fmu.getFMUstate()
                foreign = other.fmu.serializeFMUstate(state)
                _expect_error(lambda: run.fmu.deSerializeFMUstate(foreign))
                _expect_error(lambda: run.fmu.setFMUstate(state))
                other.fmu.freeFMUstate(state)
            finally:
                other.close()
        printed = capsys.readouterr().out
        if accepted:  # 1e308 that does not overflow (e.g. a hull lifted out of the water)
            assert case == "huge_input"
            assert all(math.isfinite(v) for v in run.get(outputs).values())
            run.set(sequence[n_valid + 1])
            try:
                run.fmu.doStep(t + dt, dt)
            except FMICallException as exc:
                assert exc.status == 2
            assert all(math.isfinite(v) for v in run.get(outputs).values())
            return
        assert printed.strip(), "the refused call is logged"
        assert "[ERROR]" in printed or "[DISCARD]" in printed or "refused" in printed
        # usable: the same steps as the reference give the same outputs, bit for bit
        assert run.get(outputs) == reference[n_valid][0] or case.endswith("_input")
        for k in range(n_valid, len(sequence) - 1):
            run.set(sequence[k + 1])
            run.fmu.doStep(k * dt, dt)
            assert run.get(outputs) == reference[k + 1][0]
    finally:
        run.close()


def test_gauss_seidel_master_with_feedthrough_equals_the_monolithic_system(fmu_dir):
    """An fmpy Gauss-Seidel master that reads each force right after setting the new body
    state (direct feedthrough, no doStep in between) runs the ship system exactly as the
    monolithic System does at the same step: bit for bit, here at h = 0.1 s for 10 s."""
    from models.system import assemble_ship_system
    from models.propeller import self_propulsion_rate_table9

    h, steps, n = 0.1, 100, self_propulsion_rate_table9()
    system = assemble_ship_system({"hydrostatics", "level_ice", "propeller"}, {"n": n}, h=h)
    system.record(["ship.state.vx", "ship.state.z", "ship.state.pitch"])
    reference = system.run(steps * h)
    state_names = [f"state.{v.name}" for v in load_component(SHIP_COMPONENTS[0]).ports[-1].kind.variables]
    wrench = ("fx", "fy", "fz", "mx", "my", "mz")
    body = FmuRun(fmu_dir / "ShipRigidBody.fmu", "body")
    elements = {"hydrostatics": FmuRun(fmu_dir / "Hydrostatics.fmu", "hydrostatics"),
                "level_ice": FmuRun(fmu_dir / "FittedIceResistance.fmu", "level_ice"),
                "propeller": FmuRun(fmu_dir / "Propeller.fmu", "propeller")}
    try:
        body.initialize()
        for name, element in elements.items():  # initialise like System: twice, in order
            element.initialize({}, {"n": n} if name == "propeller" else {})
        for _ in range(2):
            state = body.get(state_names)
            forces = {}
            for name, element in elements.items():
                element.set({f"hull.{k[6:]}": v for k, v in state.items()})
                out = element.get([f"force.{c}" for c in wrench])
                forces.update({f"{name}.{c}": out[f"force.{c}"] for c in wrench})
            body.set(forces)
            state = body.get(state_names)
        vx, z = [state["state.vx"]], [state["state.z"]]
        t = 0.0
        for _ in range(steps):
            body.set(forces)
            body.fmu.doStep(t, h)
            state = body.get(state_names)
            forces = {}
            for name, element in elements.items():
                element.set({f"hull.{key[6:]}": v for key, v in state.items()})
                out = element.get([f"force.{c}" for c in wrench])  # feedthrough: F(state(t+h))
                forces.update({f"{name}.{c}": out[f"force.{c}"] for c in wrench})
                element.fmu.doStep(t, h)
            t += h  # the communication points as System accumulates them (same rounding)
            vx.append(state["state.vx"])
            z.append(state["state.z"])
    finally:
        body.close()
        for element in elements.values():
            element.close()
    assert vx == list(reference["ship.state.vx"])
    assert z == list(reference["ship.state.z"])


def test_build_options_resources_start_values_and_identifier(tmp_path):
    """build_fmu(resources=, parameter_defaults=, model_identifier=): a file-path parameter
    relative to the FMU's resources folder reaches the component; start values replace the
    defaults; two identifiers of one class load side by side."""
    curve = tmp_path / "basin_curve.csv"
    curve.write_text("v,R\n0.0,0.0\n1.0,100.0\n3.0,900.0\n")
    path = build_fmu("models.open_water:OpenWaterResistance", tmp_path / "out", resources=[curve],
                     parameter_defaults={"curve_csv": "basin_curve.csv", "v_eps": 0.02},
                     model_identifier="BasinResistance")
    assert path.name == "BasinResistance.fmu"
    with zipfile.ZipFile(path) as archive:
        assert archive.read("resources/basin_curve.csv") == curve.read_bytes()
    md = read_model_description(str(path))
    starts = {v.name: v.start for v in md.modelVariables}
    assert md.coSimulation.modelIdentifier == "BasinResistance"
    assert (starts["curve_csv"], float(starts["v_eps"])) == ("basin_curve.csv", 0.02)
    plain = build_fmu("models.open_water:OpenWaterResistance", tmp_path / "out")
    basin, ittc = FmuRun(path, "basin"), FmuRun(plain, "ittc")
    try:
        basin.initialize({}, {"hull.vx": 2.0})
        ittc.initialize({}, {"hull.vx": 2.0})
        assert basin.get(["force.fx"])["force.fx"] == pytest.approx(-500.0, rel=1e-14)
        assert ittc.get(["force.fx"])["force.fx"] != basin.get(["force.fx"])["force.fx"]
    finally:
        basin.close()
        ittc.close()
    with pytest.raises(ValueError, match="no parameter"):
        build_fmu("models.spring_damper:LinearSpringDamper", tmp_path, parameter_defaults={"k": 1.0})
    with pytest.raises(ValueError, match="outside the allowed range"):
        build_fmu("models.spring_damper:LinearSpringDamper", tmp_path,
                  parameter_defaults={"stiffness_x": -1.0})
    with pytest.raises(ValueError, match="C identifier"):
        build_fmu("models.spring_damper:LinearSpringDamper", tmp_path, model_identifier="a-b")
    with pytest.raises(ValueError, match="does not exist"):
        build_fmu("models.spring_damper:LinearSpringDamper", tmp_path, resources=[tmp_path / "nope"])
    assert not list(tmp_path.glob("LinearSpringDamper*"))


def test_hydrostatics_fmu_carries_its_table(fmu_dir, tmp_path):
    """The Table 9 table is in the FMU's resources (built at build time), bit-identical to the
    package's table; the FMU's buoyancy is the table's.  (That the FMU writes no cache file
    is checked in a fresh process: tests/test_fmu_hosts.py.)"""
    from models.hydrostatics import HydrostaticTable, default_table

    with zipfile.ZipFile(fmu_dir / "Hydrostatics.fmu") as archive:
        (tmp_path / "t.npz").write_bytes(archive.read("resources/hydrostatics_table9.npz"))
    bundled, table = HydrostaticTable.load(tmp_path / "t.npz"), default_table()
    assert (bundled.volume == table.volume).all() and (bundled.z == table.z).all()
    run = FmuRun(fmu_dir / "Hydrostatics.fmu", "bundled_table")
    try:
        run.initialize({}, {"hull.z": -0.12})
        run.fmu.doStep(0.0, 0.1)
        fz = run.get(["force.fz"])["force.fz"]
    finally:
        run.close()
    assert fz == pytest.approx(table.evaluate(-0.12, 0.0, 0.0)[0], rel=1e-12)


def test_an_fmu_imports_the_runtime_only_not_the_builder():
    """Issue 17 §4: the slave script and the module it imports carry nothing of our build
    (script generation, zip, native binding): a host loading an FMU imports the runtime.
    (pythonfmu's own package imports its builder; that is not ours to drop.)"""
    import subprocess
    import sys

    from models.fmu_build import slave_script
    script = slave_script(SHIP_COMPONENTS[0])
    assert "import models.fmu_runtime" in script and "fmu_build" not in script.split('"""')[-1]
    probe = ("import sys, models.fmu_runtime; "
             "bad = [m for m in ('models.fmu_build', 'models.fmu_adapter', 'models.fmu_native') "
             "if m in sys.modules]; "
             "print(bad)")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]", out


_GUARD_SCRIPT = r"""
import ctypes, json, math, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), instanceName="guarded",
              modelIdentifier=md.coSimulation.modelIdentifier)
s.instantiate(loggingOn=False)
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
lib, c = s.dll, s.component
for name in ("fmi2GetReal", "fmi2SetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2DoStep",
             "fmi2FreeInstance"):
    getattr(lib, name).restype = ctypes.c_int if name != "fmi2FreeInstance" else None
def get(refs, kind=ctypes.c_double, call="fmi2GetReal", comp=None):
    refs_c = (ctypes.c_uint * len(refs))(*refs)
    out = (kind * len(refs))()
    status = getattr(lib, call)(comp or c, refs_c, ctypes.c_size_t(len(refs)), out)
    return status, [float(x) for x in out]
def set_(refs, values):
    refs_c = (ctypes.c_uint * len(refs))(*refs)
    vals = (ctypes.c_double * len(refs))(*values)
    return lib.fmi2SetReal(c, refs_c, ctypes.c_size_t(len(refs)), vals)
def step(comp=None):
    return lib.fmi2DoStep(comp or c, ctypes.c_double(0.0), ctypes.c_double(0.1), 1)
vx, fx = vr["hull.vx"], vr["force.fx"]
r = {}
r["set_vx"] = set_([vx], [0.5])
r["huge"] = [get([ref])[0] for ref in (2**31, 2**32 - 1, 2**32 - 2, 2**31 + vx)]
r["huge_set"] = set_([2**32 - 2], [1.0])
r["unknown_get"] = get([99999])[0]
r["mixed_set"] = set_([vx, 99999], [0.9, 1.0])
r["int_bool"] = [get([99999], ctypes.c_int, "fmi2GetInteger")[0],
                 get([vx], ctypes.c_int, "fmi2GetBoolean")[0]]
r["vx_after"] = get([vx])
r["step"] = step()
r["fx_after"] = get([fx])
lib.fmi2FreeInstance(c)
r["freed_get"] = get([vx])[0]
r["freed_step"] = step()
lib.fmi2FreeInstance(c)
r["survived"] = True
print(json.dumps(r))
"""


def test_value_references_and_instance_handles_are_checked(tmp_path):
    """Issue 33 part 6. Before: fmi2GetReal with a value reference >= 2**31 read another
    variable (pythonfmu passes references as C ints: 2**32 - 2 became index -2) with fmi2OK;
    an unknown reference answered fmi2OK with NaN and failed the instance for good (every
    later get NaN, every doStep refused); a freed handle used again segfaulted, a double free
    aborted; a missing slave script segfaulted in fmi2Instantiate. Now: each such call is
    fmi2Error, nothing read or written, the instance goes on; the shim keeps a registry of live
    instances and refuses the others; no instance, and the cause, without the script."""
    import json
    import subprocess
    import sys

    from models.open_water import OpenWaterResistance
    path = build_fmu("models.open_water:OpenWaterResistance", tmp_path / "out")
    proc = subprocess.run([sys.executable, "-c", _GUARD_SCRIPT, str(path)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    error, ok = 3, 0
    assert r["set_vx"] == ok
    assert r["huge"] == [error] * 4 and r["huge_set"] == error
    assert r["unknown_get"] == error and r["mixed_set"] == error
    assert r["int_bool"] == [error, error]   # 99999 unknown; hull.vx is not a Boolean
    assert r["vx_after"] == [ok, [0.5]]        # the mixed set wrote nothing
    assert r["step"] == ok                     # not failed by the bad references
    expected = -OpenWaterResistance().resistance(0.5)
    assert r["fx_after"][0] == ok and r["fx_after"][1][0] == pytest.approx(expected, rel=1e-12)
    assert expected < 0
    assert r["freed_get"] == error and r["freed_step"] == error and r["survived"]
    said = proc.stdout + proc.stderr     # the shim logs through fmpy's logger (stdout)
    assert "is not a live instance of this FMU" in said
    assert "value reference 4294967294 is not a variable of this FMU" in said
    # an FMU whose slave script is missing: no instance and the cause (a segfault before)
    unpacked = tmp_path / "unpacked"
    with zipfile.ZipFile(path) as archive:
        archive.extractall(unpacked)
    module = (unpacked / "resources" / "slavemodule.txt").read_text().strip()
    (unpacked / "resources" / f"{module}.py").unlink()
    instantiate = ("import sys\nfrom fmpy import read_model_description\n"
                   "from fmpy.fmi2 import FMU2Slave\nd = sys.argv[1]\n"
                   "md = read_model_description(d + '/modelDescription.xml')\n"
                   "s = FMU2Slave(guid=md.guid, unzipDirectory=d, instanceName='x',\n"
                   "              modelIdentifier=md.coSimulation.modelIdentifier)\n"
                   "try:\n    s.instantiate(loggingOn=False)\nexcept Exception as exc:\n"
                   "    print('refused:', exc)\n")
    proc = subprocess.run([sys.executable, "-c", instantiate, str(unpacked)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "refused: Failed to instantiate model" in proc.stdout
    assert (f"the FMU cannot start: the FMU's slave script {unpacked}/resources/{module}.py is "
            f"missing") in proc.stderr
