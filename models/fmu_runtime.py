"""The FMU runtime: what an FMU built by :mod:`models.fmu_build` imports when a host loads it.

The generic pythonfmu slave :class:`ComponentSlave` around one Component class, the component
lookup and names, the FMU state format, the status channel to the native shim; nothing of the
build (script generation, zip: :mod:`models.fmu_build`; the native libraries:
:mod:`models.fmu_native`).  Overview of the FMU:

The FMU is a thin shell around the very class the monolithic system runs:

* :func:`slave_script` generates a few-line pythonfmu script per component, with a module name
  and a slave class name unique to that component (``ship_fitted_ice_resistance_fmu.py``,
  class ``FittedIceResistanceFmu``).  FMUs loaded into one process share one Python
  interpreter, so two FMUs whose scripts had the same module name would collide.
* The script's class derives from :class:`ComponentSlave`, which registers one FMI variable per
  component signal and parameter and forwards ``do_step`` to ``Component.step``.
* :func:`build_fmu` runs ``pythonfmu.builder.FmuBuilder.build_FMU`` on that script and writes
  ``<out_dir>/<ComponentClass>.fmu`` atomically.

Runtime: by default the FMU does not embed the ``models`` package; its script imports the
component from the ``ice-ridge-dem`` package of the Python environment that built it.
``resources/ridge_fmu_environment.txt`` declares that environment: its folders
(``RIDGE_FMU_PYTHONPATH`` replaces them), the packages the FMU imports with their versions at
build time; the script checks it at fmi2Instantiate (one fmi2Error message naming what is
missing) and points numba's cache at a per-user folder before numba is imported.  Built with
``embed_code`` the FMU carries the project packages it runs in its resources and runs a
per-user copy of them named by their digest, first on ``sys.path``.  The GUID hashes the project code it runs, embedded or not.  On Linux the FMU binary is a small native shim around pythonfmu's,
bound to the building interpreter's libpython (:mod:`models.fmu_native`), so C/C++ hosts load
it, get the FMI statuses right and exit cleanly.

FMI mapping (variable order = value references):

* inputs  -> ``Real``, causality="input", variability="continuous", start = ``Variable.start``;
* outputs -> ``Real``, causality="output", variability="continuous", initial="calculated"
  (listed in ModelStructure/InitialUnknowns): they are computed by ``Component.initialize``
  from the parameters and the inputs set during initialisation mode;
* parameters -> ``Real``/``Integer``/``Boolean``/``String`` by ``Parameter.type``,
  causality="parameter", variability="fixed", initial="exact", start = default (or the
  ``parameter_defaults`` of :func:`build_fmu`), ``min``/``max`` from the range.  They can be
  set until ``exit_initialization_mode``.  Force elements with a rigid-body-state input also
  get ``input_extrapolation`` (:data:`INPUT_EXTRAPOLATION`);
* every unit is written as a ``unit`` attribute with a matching ``UnitDefinitions`` entry (with
  SI ``BaseUnit`` exponents where the unit string is recognised);
* ``ModelStructure/Outputs`` lists each output's ``dependencies`` from
  ``Component.output_dependencies`` (empty for outputs that depend on no input); reading an
  output after an input changed calls ``Component.evaluate`` (direct feedthrough);
* ``canGetAndSetFMUstate`` and ``canSerializeFMUstate`` are true: the state is the component's
  ``get_state()`` plus the slave's bookkeeping, serialised with ``numpy.savez`` (no pickle).
  fmi2SetFMUstate and fmi2DeSerializeFMUstate of a state that is not this FMU's (garbage, a
  truncated buffer, another FMU's state, parameters out of range) answer fmi2Error with the
  cause and change nothing.

Errors.  A step is committed only when it is valid: a step size that is not finite and
positive, a communication point other than the instance's time, non-finite inputs, a step the
component refuses (``step`` returns False; it then keeps its state) are answered with
fmi2Discard and a log line; the instance keeps its last valid state and outputs, and a master
may retry (e.g. with a smaller step; fmi2Terminated stays false).  Errors that make the
instance unusable -- a parameter
outside its range, a parameter set after initialisation, an output set, ``initialize`` or
``step`` raising, initial outputs that are not finite -- are logged with fmi2Error status naming
the cause; from then on every ``do_step`` answers fmi2Discard with fmi2Terminated true, every
get/set logs the cause again, and the outputs read NaN.  They are not raised as Python
exceptions, because pythonfmu 0.7.0 turns those into fmi2Fatal and then releases objects twice
(:func:`_guard_fmi_call` keeps an unexpected exception from crashing the interpreter right
away).  pythonfmu 0.7.0 itself can only answer fmi2OK, fmi2Discard (``do_step`` returning
False) or fmi2Fatal; a stronger status goes through :func:`_report_status` to the shim.
"""
from __future__ import annotations

import functools
import importlib
import io
import logging
import math
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real, String

from models.component import RIGID_BODY_STATE, Component, Parameter
from models.fmu_units import base_unit_exponents

_LOGGER = logging.getLogger("models.fmu")
_COMPONENT_PATH = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_]\w*$")


# --------------------------------------------------------------------------------------------
# component lookup and names
# --------------------------------------------------------------------------------------------
def load_component(component_path: str) -> type[Component]:
    """Import ``"package.module:ClassName"`` and return the Component subclass."""
    if not isinstance(component_path, str) or not _COMPONENT_PATH.match(component_path):
        raise ValueError(
            f"component_path must look like 'package.module:ClassName', got {component_path!r}"
        )
    module_name, class_name = component_path.split(":")
    module = importlib.import_module(module_name)
    cls = getattr(module, class_name, None)
    if not (isinstance(cls, type) and issubclass(cls, Component)):
        raise ValueError(f"component_path {component_path!r} does not name a Component subclass")
    if getattr(cls, "__abstractmethods__", None):
        raise ValueError(f"component_path {component_path!r} names an abstract class")
    return cls


def _snake(name: str) -> str:
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", "_", name).lower()


@dataclass(frozen=True)
class FmuNames:
    """Names derived from a component path; all unique per component class name."""

    model_identifier: str  # FMI modelName/modelIdentifier and FMU file stem, e.g. FittedIceResistance
    module: str            # slave script module, e.g. ship_fitted_ice_resistance_fmu
    slave_class: str       # slave class in that script, e.g. FittedIceResistanceFmu

    @property
    def fmu_file(self) -> str:
        return f"{self.model_identifier}.fmu"


_IDENTIFIER = re.compile(r"^[A-Za-z_]\w*$")


def fmu_names(component_path: str, model_identifier: str | None = None) -> FmuNames:
    """Names for the FMU of ``component_path``; ``model_identifier`` (a C identifier) replaces
    the default, the component's class name."""
    identifier = component_path.split(":")[-1] if model_identifier is None else model_identifier
    if not isinstance(identifier, str) or not _IDENTIFIER.match(identifier):
        raise ValueError(f"model_identifier must be a C identifier (letters, digits, '_'), "
                         f"got {identifier!r}")
    return FmuNames(identifier, f"ship_{_snake(identifier)}_fmu", f"{identifier}Fmu")


# --------------------------------------------------------------------------------------------
# the slave
# --------------------------------------------------------------------------------------------
#: Default experiment written into every modelDescription (the ship system's scale: 30 s runs;
#: 0.05 s is inside the stable communication-step range of every master, see README).
DEFAULT_EXPERIMENT = DefaultExperiment(start_time=0.0, stop_time=30.0, step_size=0.05)

#: ``_fmu_state_to_bytes`` format tag and version.
STATE_FORMAT = "ridge-fmu-state"
STATE_VERSION = 1


def _time_tolerance(t: float) -> float:
    """How far a doStep's communication point may be from the instance's time [s]."""
    return 1e-9 * max(1.0, abs(t))


def _from_array(value):
    """A state entry as stored (numpy array) back to a Python scalar/str or a numpy array."""
    array = np.asarray(value)
    return array.item() if array.ndim == 0 else array.copy()


#: FMU-only parameter of every force element with a rigid-body-state input (see
#: :func:`adapter_parameters`).
INPUT_EXTRAPOLATION = Parameter(
    "input_extrapolation", True, "",
    "true: the outputs after doStep(t, h) are those at t + h for the body state extrapolated "
    "from its pose, velocity and acceleration inputs at t (removes a Jacobi master's one-step "
    "lag; setting new inputs and reading the outputs gives the exact feedthrough value); "
    "false: the outputs of the inputs at t", type=bool)


def adapter_parameters(cls: type[Component]) -> tuple[Parameter, ...]:
    """Parameters the FMU has beyond the component's: ``input_extrapolation`` for a component
    with direct feedthrough and a RIGID_BODY_STATE input port (every ship force element)."""
    if cls.direct_feedthrough and _state_input_ports(cls):
        return (INPUT_EXTRAPOLATION,)
    return ()


def _state_input_ports(cls: type[Component]) -> list[str]:
    return [port.name for port in cls.ports
            if port.causality == "input" and port.kind == RIGID_BODY_STATE]


#: Rigid-body-state signals extrapolated over a step: value <- (rate, rate of rate).
_EXTRAPOLATED = {
    "x": ("vx", "ax"), "y": ("vy", "ay"), "z": ("vz", "az"),
    "roll": ("wx", "alpha_x"), "pitch": ("wy", "alpha_y"), "yaw": ("wz", "alpha_z"),
    "vx": ("ax", None), "vy": ("ay", None), "vz": ("az", None),
    "wx": ("alpha_x", None), "wy": ("alpha_y", None), "wz": ("alpha_z", None),
}


def _non_finite(names, values) -> list[str]:
    """``"name = value"`` for each of ``names`` whose value is not finite."""
    return [f"{name} = {values[name]}" for name in names if not math.isfinite(values[name])]


def _out_of_range(ranges, values) -> list[str]:
    """``"name = value [unit] outside [low, high]"`` for each input of ``ranges`` (name ->
    (low, high, unit)) whose finite value is outside its physical range."""
    return [f"{name} = {values[name]!r} {unit} outside its range [{low:g}, {high:g}]"
            for name, (low, high, unit) in ranges.items()
            if math.isfinite(values[name]) and not low <= values[name] <= high]


#: The helper's ``ridge_fmu_report_status`` (ctypes), once found (see :func:`_report_status`).
_STATUS_CHANNEL: list = []


def _report_status(status: Fmi2Status, terminate: bool = False, message: str = "") -> None:
    """Tell the FMU's native shim (:mod:`models.fmu_native`) that the FMI call in progress on
    this thread returns at least ``status`` (pythonfmu 0.7.0 itself answers fmi2OK, fmi2Discard
    for a refused doStep, or fmi2Fatal), and for a doStep whether the instance wants to
    terminate (fmi2Terminated); ``message``, if given, is logged by the shim through the host's
    logger (for calls on the class, which have no instance to log with).  Does nothing without
    the native layer (an FMU in a Python host built where no compiler was found)."""
    if not _STATUS_CHANNEL:
        try:
            import ctypes

            helper = ctypes.CDLL(NATIVE_HELPER, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
            report = helper.ridge_fmu_report_status
            report.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p]
            report.restype = None
        except (OSError, AttributeError):  # not loaded (yet) or an older helper: look again next time
            return
        _STATUS_CHANNEL.append(report)
    _STATUS_CHANNEL[0](int(status), int(bool(terminate)), message.encode("utf-8", "replace"))


def _interrupted(exc: BaseException) -> bool:
    """True when ``exc`` is, or was caused by, a KeyboardInterrupt (SIGINT or SIGTERM taken by
    a Python host while the component ran)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class ComponentSlave(Fmi2Slave):
    """Generic pythonfmu slave around one Component class (set ``component_path`` in a subclass;
    optional ``model_identifier`` and ``parameter_start`` (parameter start values) too).

    Lifecycle: parameters and inputs may be set after instantiation and in initialisation
    mode; ``exit_initialization_mode`` constructs the component with the parameters (file-path
    parameters, ``Component.resource_parameters``, resolved against the FMU's resources
    folder), copies the inputs in and calls ``initialize(start_time)``; each ``do_step`` copies
    the inputs in, calls ``step(t, dt)`` and copies the outputs out.  Reading an output after an
    input changed calls ``Component.evaluate`` first when the class has ``direct_feedthrough``.
    FMU state: :meth:`_get_fmu_state` / :meth:`_set_fmu_state` (component state plus this
    slave's bookkeeping), serialised with ``numpy.savez`` (no pickle).
    """

    component_path: ClassVar[str] = ""
    model_identifier: ClassVar[str] = ""
    parameter_start: ClassVar[dict] = {}
    #: {input: start value} replacing ``Variable.start`` (build_fmu's ``input_start``).
    input_start: ClassVar[dict] = {}
    #: (start, stop, step) s of the DefaultExperiment (build_fmu's ``default_experiment``);
    #: None = :data:`DEFAULT_EXPERIMENT`.
    experiment: ClassVar[tuple | None] = None
    default_experiment = DEFAULT_EXPERIMENT

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.__dict__.get("experiment") is not None:
            start, stop, step = cls.experiment
            cls.default_experiment = DefaultExperiment(start_time=start, stop_time=stop,
                                                       step_size=step)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        cls = load_component(type(self).component_path)
        self.component_class = cls
        self.modelName = type(self).model_identifier or cls.__name__
        doc = (cls.__doc__ or "").strip().splitlines()
        self.description = cls.description or (doc[0] if doc else cls.__name__)
        self.author = "ice-ridge-dem"
        self.version = _package_version()
        self.copyright = None
        self.license = None

        all_parameters = cls.parameters + adapter_parameters(cls)
        self._adapter_parameter_names = {p.name for p in adapter_parameters(cls)}
        self._state_ports = _state_input_ports(cls)
        self._parameter_defs = {p.name: p for p in all_parameters}
        start = dict(type(self).parameter_start)
        self._parameters = {p.name: start.get(p.name, p.default) for p in all_parameters}
        input_start = type(self).input_start
        self._inputs = {name: float(input_start.get(name, var.start))
                        for name, var in cls.signals("input")}
        self._outputs = {name: float(var.start) for name, var in cls.signals("output")}
        self._input_names = tuple(self._inputs)
        self._output_names = tuple(self._outputs)
        self._feedthrough = bool(cls.direct_feedthrough)
        self._units: dict[str, str] = {}
        self._bounds: dict[str, tuple[str | None, str | None]] = {}
        self._component: Component | None = None
        self._component_current = False  # True when _component reflects current params/inputs
        self._inputs_changed = False      # an input was set since the last step/evaluation
        self._in_initialization = False
        self._initialized = False
        self._start_time = 0.0
        self._time = 0.0                  # the instance's current communication point
        self._failure: str | None = None  # reason the instance is unusable, see _fail

        #: inputs with a physical range: name -> (low, high, unit)
        self._input_ranges = {name: (var.low, var.high, var.unit)
                              for name, var in cls.signals("input")
                              if math.isfinite(var.low) or math.isfinite(var.high)}
        for name, var in cls.signals():
            low = repr(float(var.low)) if math.isfinite(var.low) else None
            high = repr(float(var.high)) if math.isfinite(var.high) else None
            if low is not None or high is not None:
                self._bounds[name] = (low, high)
        for name, var in cls.signals("input"):
            self._register(Real(name, start=self._inputs[name], causality=Fmi2Causality.input,
                                variability=Fmi2Variability.continuous,
                                description=var.description or None,
                                getter=self._input_getter(name), setter=self._input_setter(name)),
                           var.unit)
        for name, var in cls.signals("output"):
            self._register(Real(name, causality=Fmi2Causality.output,
                                variability=Fmi2Variability.continuous,
                                initial=Fmi2Initial.calculated,
                                description=var.description or None,
                                getter=self._output_getter(name), setter=self._output_setter(name)),
                           var.unit)
        types = {float: Real, int: Integer, bool: Boolean, str: String}
        for par in all_parameters:
            fmi_type = types.get(par.type)
            if fmi_type is None:
                raise ValueError(f"{cls.__name__}: parameter {par.name!r} has unsupported type {par.type}")
            self._register(fmi_type(par.name, causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                                    description=par.description or None,
                                    getter=self._parameter_getter(par.name),
                                    setter=self._parameter_setter(par.name)),
                           par.unit if fmi_type is Real else "")
            if par.type in (float, int):
                fmt = (lambda x: repr(float(x))) if par.type is float else (lambda x: str(int(x)))
                low = fmt(par.low) if math.isfinite(par.low) else None
                high = fmt(par.high) if math.isfinite(par.high) else None
                if low is not None or high is not None:
                    self._bounds[par.name] = (low, high)
        self._index_reals()

    # -- variable plumbing (closures keep the per-call cost to one dict access) ------------
    def _register(self, var, unit: str) -> None:
        self.register_variable(var, nested=False)
        if unit:
            self._units[var.name] = unit

    def _input_getter(self, name):
        inputs = self._inputs
        return lambda: inputs[name]

    def _input_setter(self, name):
        def set_input(value):
            self._inputs[name] = float(value)
            self._component_current = False
            self._inputs_changed = True
        return set_input

    def _output_getter(self, name):
        outputs = self._outputs

        def get_output():
            if self._failure is not None:
                return math.nan  # never a plausible-looking number from a failed instance
            if self._in_initialization and not self._component_current:
                self._build_and_initialize()
                if self._failure is not None:
                    return math.nan
            elif self._inputs_changed and self._initialized:
                self._evaluate()
            return outputs[name]
        return get_output

    def _output_setter(self, name):
        def refuse(value):
            self._fail(f"{name!r} is an output and cannot be set")
        return refuse

    def _parameter_getter(self, name):
        parameters = self._parameters
        return lambda: parameters[name]

    def _parameter_setter(self, name):
        definition = self._parameter_defs[name]

        def set_parameter(value):
            if self._initialized:
                self._fail(f"parameter {name!r} has variability 'fixed' and cannot be changed "
                           f"after initialisation")
                return
            try:
                self._parameters[name] = definition.validate(value)
            except ValueError as exc:
                self._fail(str(exc))
                return
            self._component_current = False
        return set_parameter

    def _fail(self, reason: str, log: bool = True) -> None:
        """Put the instance into the failed state.

        pythonfmu 0.7.0 turns a Python exception into fmi2Fatal and then mishandles its
        references (see :func:`_guard_fmi_call`), so foreseeable errors are not raised: the
        reason is logged with fmi2Error status, every later ``do_step`` answers fmi2Discard with
        the reason and fmi2Terminated true, every later get/set logs it, and the outputs read
        NaN.  The first reason is kept.
        """
        if self._failure is None:
            self._failure = reason
        if log:
            self._error(f"{self.modelName} ({self.instance_name}): {reason}")

    def log(self, msg: str, status: Fmi2Status = Fmi2Status.ok, category=None, debug=None):
        """pythonfmu's, with '%' escaped: pythonfmu 0.7.0 hands the message to the host's logger
        as its format, and the host formats it (FMI: the message is a printf format; fmpy and
        the C host do): a '%' in a message -- a file name the user typed -- read garbage
        arguments ('%d-%s' printed '3-'), and the C host segfaulted."""
        super().log(str(msg).replace("%", "%%"), status, category)

    def _error(self, message: str, status: Fmi2Status = Fmi2Status.error) -> None:
        self.log(message, status)
        # pythonfmu drops FMU log messages of instances created with loggingOn=false; the
        # Python logger still reaches stderr (or the host application's handlers).
        _LOGGER.error(message)

    def _failed_call(self, call: str) -> None:
        self._error(f"{self.modelName} ({self.instance_name}): {call} on an instance that failed "
                    f"earlier: {self._failure}")

    # -- fast Real access (the co-simulation hot path; pythonfmu's generic version does a
    #    dict lookup and an isinstance check per value) ------------------------------------
    def _index_reals(self) -> None:
        size = len(self.vars)
        self._real_getters = [None] * size
        self._real_setters = [None] * size
        for vr, var in self.vars.items():
            if isinstance(var, Real):
                self._real_getters[vr] = var.getter
                self._real_setters[vr] = var.setter

    def _refused_references(self, call: str, vrs, kind) -> bool:
        """True (after logging and reporting fmi2Error for this call) when a value reference in
        ``vrs`` is not a variable of type ``kind`` of this FMU. The call then reads or writes
        nothing and the instance stays as it was: a host's wrong reference is that call's
        error, not the instance's (it was failed for good, and every later fmi2GetReal answered
        fmi2OK with NaN). pythonfmu hands references >= 2**31 over as negative numbers (a
        Python list index from the end: another variable's value before)."""
        variables = self.vars
        bad = [vr for vr in vrs if not isinstance(variables.get(vr), kind)]
        if not bad:
            return False
        shown = [vr % 2**32 for vr in bad[:5]]
        more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
        message = (f"{self.modelName} ({self.instance_name}): {call}: value reference(s) "
                   f"{shown}{more} are not {kind.__name__} variables of this FMU (its model "
                   f"description lists them); refused with fmi2Error, nothing read or written")
        self._error(message)
        _report_status(Fmi2Status.error)
        return True

    def get_real(self, vrs):
        getters = self._real_getters
        try:
            values = [getters[vr]() for vr in vrs] if min(vrs, default=0) >= 0 else None
        except (IndexError, TypeError):
            values = None
        if values is None:
            self._refused_references("fmi2GetReal", vrs, Real)
            return [math.nan] * len(vrs)
        if self._failure is not None and self._initialized:
            self._failed_call("fmi2GetReal (values are NaN)")
        return values

    def set_real(self, vrs, values):
        setters = self._real_setters
        try:
            chosen = [setters[vr] for vr in vrs] if min(vrs, default=0) >= 0 else None
        except (IndexError, TypeError):
            chosen = None
        if chosen is None or any(setter is None for setter in chosen):
            self._refused_references("fmi2SetReal", vrs, Real)
            return
        if self._failure is not None and self._initialized:
            self._failed_call("fmi2SetReal (ignored)")
            return
        for setter, value in zip(chosen, values):
            setter(value)

    # the other types: pythonfmu's, after the same check (it raised KeyError / TypeError, and a
    # Python exception is fmi2Fatal)
    def get_integer(self, vrs):
        if self._refused_references("fmi2GetInteger", vrs, Integer):
            return [0] * len(vrs)
        return super().get_integer(vrs)

    def get_boolean(self, vrs):
        if self._refused_references("fmi2GetBoolean", vrs, Boolean):
            return [False] * len(vrs)
        return super().get_boolean(vrs)

    def get_string(self, vrs):
        if self._refused_references("fmi2GetString", vrs, String):
            return [""] * len(vrs)
        return super().get_string(vrs)

    def set_integer(self, vrs, values):
        if not self._refused_references("fmi2SetInteger", vrs, Integer):
            super().set_integer(vrs, values)

    def set_boolean(self, vrs, values):
        if not self._refused_references("fmi2SetBoolean", vrs, Boolean):
            super().set_boolean(vrs, values)

    def set_string(self, vrs, values):
        if not self._refused_references("fmi2SetString", vrs, String):
            super().set_string(vrs, values)

    # -- model description ------------------------------------------------------------------
    def to_xml(self, model_options=dict()) -> Element:
        root = super().to_xml(model_options)
        root.set("guid", GUID_PLACEHOLDER)  # build_fmu replaces it by a digest of the content
        variables = root.find("ModelVariables")
        for scalar in variables:
            name = scalar.get("name")
            unit = self._units.get(name)
            real = scalar.find("Real")
            if unit and real is not None:
                real.set("unit", unit)
            if name in self._bounds:
                typed = scalar[0]
                low, high = self._bounds[name]
                if low is not None:
                    typed.set("min", low)
                if high is not None:
                    typed.set("max", high)
        if self._units:
            definitions = Element("UnitDefinitions")
            for unit in sorted(set(self._units.values())):
                unit_node = SubElement(definitions, "Unit", name=unit)
                exponents = base_unit_exponents(unit)
                if exponents:
                    SubElement(unit_node, "BaseUnit", {k: str(v) for k, v in exponents.items()})
            position = list(root).index(root.find("CoSimulation")) + 1
            root.insert(position, definitions)
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None:
            index = {var.name: vr + 1 for vr, var in self.vars.items()}
            by_index = {vr + 1: var.name for vr, var in self.vars.items()}
            dependencies = self.component_class.output_dependencies()
            for unknown in outputs:
                name = by_index[int(unknown.get("index"))]
                unknown.set("dependencies", " ".join(str(index[d]) for d in dependencies[name]))
            initial_unknowns = SubElement(structure, "InitialUnknowns")
            for unknown in outputs:
                SubElement(initial_unknowns, "Unknown", index=unknown.get("index"))
        return root

    # -- FMI calls --------------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if not math.isfinite(start_time):
            self._fail(f"setup_experiment: start time {start_time!r} s is not finite")
            return
        self._start_time = float(start_time)
        self._component_current = False

    def enter_initialization_mode(self):
        self._in_initialization = True

    def exit_initialization_mode(self):
        if self._failure is None and not self._component_current:
            self._build_and_initialize()
        self._in_initialization = False
        self._initialized = True
        self._inputs_changed = False

    def _component_parameters(self) -> dict:
        """The parameters as the component gets them: relative file paths resolved against
        the FMU's resources folder."""
        params = {name: value for name, value in self._parameters.items()
                  if name not in self._adapter_parameter_names}
        for name in self.component_class.resource_parameters:
            value = params.get(name)
            if value and not os.path.isabs(value) and self.resources:
                params[name] = os.path.join(self.resources, value)
        return params

    def _build_and_initialize(self):
        bad = _out_of_range(self._input_ranges, self._inputs)
        if bad:
            self._fail(f"initialisation failed: input(s) {'; '.join(bad)}")
            return
        try:
            component = self.component_class(**self._component_parameters())
            for name in self._input_names:
                component[name] = self._inputs[name]
            component.initialize(self._start_time)
        except Exception as exc:  # e.g. a missing table file, non-finite initial inputs
            self._fail(f"initialisation failed: {type(exc).__name__}: {exc}")
            return
        values = component.values
        bad = _non_finite(self._output_names, values)
        if bad:
            self._fail(f"initialisation failed: non-finite output(s) {', '.join(bad)} from the "
                       f"parameters and initial inputs")
            return
        for name in self._output_names:
            self._outputs[name] = values[name]
        self._component = component
        self._component_current = True
        self._time = self._start_time

    def _evaluate(self):
        """Direct feedthrough: outputs for the inputs set since the last step or evaluation."""
        self._inputs_changed = False
        component = self._component
        if component is None or not self._feedthrough:
            return
        values = component.values
        inputs = self._inputs
        bad = _out_of_range(self._input_ranges, inputs)
        if bad:  # the next doStep refuses them; the outputs keep the last valid inputs' values
            self._error(f"{self.modelName}: input(s) {'; '.join(bad)} at t={self._time} s: the "
                        f"outputs keep their last values", Fmi2Status.warning)
            return
        for name in self._input_names:
            values[name] = inputs[name]
        try:
            component.evaluate()
        except Exception as exc:
            self._fail(f"evaluating the outputs at t={self._time} s raised {type(exc).__name__}: {exc}")
            return
        outputs = self._outputs
        bad = [name for name in self._output_names if not math.isfinite(values[name])]
        if bad:  # the component's contract is to leave them; keep the last valid ones
            self._error(f"{self.modelName}: the inputs at t={self._time} s give non-finite "
                        f"output(s) {bad}; they keep their last values", Fmi2Status.warning)
            for name in self._output_names:
                values[name] = outputs[name]
            return
        for name in self._output_names:
            outputs[name] = values[name]

    def do_step(self, current_time, step_size):
        accepted = self._do_step(current_time, step_size)
        if not accepted and self._failure is not None:
            # fmi2Discard (pythonfmu's answer to False) with fmi2Terminated true: this instance
            # cannot go on; a refusal of a valid instance leaves fmi2Terminated false (a retry
            # with a smaller step or other inputs is possible)
            _report_status(Fmi2Status.discard, terminate=True)
        return accepted

    def _do_step(self, current_time, step_size):
        if self._failure is not None:
            self._failed_call(f"fmi2DoStep from t={current_time} s (refused)")
            return False
        component = self._component
        if component is None or not self._initialized:
            self._fail("do_step called before exit_initialization_mode")
            return False
        if not (math.isfinite(step_size) and step_size > 0.0):
            self._error(f"{self.modelName}: doStep refused: communication step size {step_size!r} s "
                        f"must be finite and > 0; the instance stays at t={self._time} s")
            return False
        if not (math.isfinite(current_time)
                and abs(current_time - self._time) <= _time_tolerance(self._time)):
            self._error(f"{self.modelName}: doStep refused: communication point {current_time!r} s "
                        f"is not the instance's time {self._time!r} s (use fmi2SetFMUstate to "
                        f"go back); the instance stays at t={self._time} s")
            return False
        inputs = self._inputs
        bad = _non_finite(self._input_names, inputs)
        if bad:
            self.log(f"{self.modelName}: step from t={current_time} s refused: non-finite "
                     f"input(s) {', '.join(bad)}; the instance keeps its state and outputs at "
                     f"t={self._time} s, a retry with finite inputs is possible", Fmi2Status.discard)
            return False
        bad = _out_of_range(self._input_ranges, inputs)
        if bad:
            self.log(f"{self.modelName}: step from t={current_time} s refused: input(s) "
                     f"{'; '.join(bad)}; the instance keeps its state and outputs at "
                     f"t={self._time} s, a retry with inputs in range is possible",
                     Fmi2Status.discard)
            return False
        values = component.values
        for name in self._input_names:
            values[name] = inputs[name]
        self._inputs_changed = False
        try:
            accepted = component.step(current_time, step_size)
        except Exception as exc:
            # a stop signal of a Python host (Ctrl-C) inside compiled code surfaces as a
            # SystemError caused by the KeyboardInterrupt: the host reports the interrupt, so
            # the failure is recorded without a log line of its own
            self._fail(f"step from t={current_time} s by {step_size} s raised "
                       f"{type(exc).__name__}: {exc}", log=not _interrupted(exc))
            return False
        if not accepted:
            # a component may say why (Component.refusal_reason, e.g. the DEM engine's guard)
            cause = getattr(component, "refusal_reason", None) or (
                "inputs out of range or a non-finite result, e.g. an overflowing force")
            self.log(f"{self.modelName}: step from t={current_time} s by {step_size} s refused "
                     f"by the component ({cause}); the instance keeps its state and outputs at "
                     f"t={self._time} s, a retry (e.g. with a smaller step) is possible",
                     Fmi2Status.discard)
            return False
        outputs = self._outputs
        bad = _non_finite(self._output_names, values)
        if bad:
            self._fail(f"step from t={current_time} s by {step_size} s gave non-finite "
                       f"output(s) {', '.join(bad)}; the component state is no longer valid")
            return False
        for name in self._output_names:
            outputs[name] = values[name]
        self._time = current_time + step_size
        if self._parameters.get("input_extrapolation"):
            self._extrapolate_outputs(step_size)
        return True

    def _extrapolate_outputs(self, h: float) -> None:
        """Outputs at the end of the step for the rigid-body-state inputs extrapolated from t to
        t + h (pose by velocity and acceleration, velocity by acceleration); the component's
        inputs are put back afterwards.  Left as they are where the prediction is not finite."""
        component = self._component
        values = component.values
        inputs = self._inputs
        for port in self._state_ports:
            for name, (rate, rate2) in _EXTRAPOLATED.items():
                value = inputs[f"{port}.{name}"] + inputs[f"{port}.{rate}"] * h
                if rate2 is not None:
                    value += 0.5 * inputs[f"{port}.{rate2}"] * h * h
                values[f"{port}.{name}"] = value
        try:
            component.evaluate()
        except Exception as exc:
            self._fail(f"evaluating the outputs at the extrapolated inputs raised "
                       f"{type(exc).__name__}: {exc}")
            return
        outputs = self._outputs
        if all(math.isfinite(values[name]) for name in self._output_names):
            for name in self._output_names:
                outputs[name] = values[name]
        for name in self._input_names:
            values[name] = inputs[name]

    # -- FMU state ----------------------------------------------------------------------------
    def _get_fmu_state(self):
        """The full instance state as a flat dict of numpy arrays: ``s.*`` slave bookkeeping,
        ``p.*`` parameters, ``c.*`` the component's :meth:`Component.get_state`."""
        state = {
            "s.format": STATE_FORMAT, "s.version": STATE_VERSION, "s.model": self.modelName,
            "s.initialized": self._initialized, "s.in_initialization": self._in_initialization,
            "s.start_time": self._start_time, "s.time": self._time,
            "s.failure": self._failure or "", "s.failed": self._failure is not None,
            "s.component_current": self._component_current,
            "s.inputs_changed": self._inputs_changed,
            "s.inputs": [self._inputs[n] for n in self._input_names],
            "s.outputs": [self._outputs[n] for n in self._output_names],
            "s.has_component": self._component is not None,
        }
        for name, value in self._parameters.items():
            state[f"p.{name}"] = value
        if self._component is not None:
            for key, value in self._component.get_state().items():
                state[f"c.{key}"] = value
        return {key: np.array(value) for key, value in state.items()}

    def _set_fmu_state(self, state):
        try:
            get = self._checked_state(state)
        except Exception as exc:  # nothing changed: the instance stays as it was
            self._refuse_state(f"not a state of this FMU ({type(exc).__name__}: {exc})")
            return
        backup = self._get_fmu_state()
        try:
            self._restore(get)
        except Exception as exc:  # e.g. a component state that does not fit: go back
            try:
                self._restore(self._checked_state(backup))
            except Exception as again:
                self._fail(f"fmi2SetFMUstate: restoring the component failed "
                           f"({type(exc).__name__}: {exc}) and so did going back to the state "
                           f"before the call ({type(again).__name__}: {again})")
                _report_status(Fmi2Status.error)
                return
            self._refuse_state(f"restoring the component failed ({type(exc).__name__}: {exc})")

    def _refuse_state(self, cause: str) -> None:
        """fmi2SetFMUstate answers fmi2Error: a rollback master must not believe it restored."""
        self._error(f"{self.modelName} ({self.instance_name}): fmi2SetFMUstate refused: "
                    f"{cause}; the instance keeps its state at t={self._time} s")
        _report_status(Fmi2Status.error)

    @classmethod
    def _state_layout(cls) -> tuple[str, dict, int, int]:
        """(model name, parameter definitions, number of inputs, number of outputs) of the
        states of this FMU (the class's own, cached)."""
        layout = cls.__dict__.get("_layout")
        if layout is None:
            component = load_component(cls.component_path)
            definitions = {p.name: p for p in component.parameters + adapter_parameters(component)}
            layout = (cls.model_identifier or component.__name__, definitions,
                      len(component.input_names()), len(component.output_names()))
            cls._layout = layout
        return layout

    @classmethod
    def _checked_state(cls, state) -> dict:
        """The state as plain values, checked against this FMU: its format and version, model,
        bookkeeping entries, parameters (each in its range) and the numbers of inputs and
        outputs.  Raises ValueError naming what does not fit."""
        if not isinstance(state, dict):
            raise ValueError(f"got a {type(state).__name__}")
        get = {key: _from_array(value) for key, value in state.items()}
        if get.get("s.format") != STATE_FORMAT or get.get("s.version") != STATE_VERSION:
            raise ValueError(get.get("s.error") or f"format {get.get('s.format')!r} "
                             f"version {get.get('s.version')!r}, expected {STATE_FORMAT!r} "
                             f"version {STATE_VERSION}")
        model, definitions, n_inputs, n_outputs = cls._state_layout()
        if get.get("s.model") != model:
            raise ValueError(f"a state of {get.get('s.model')!r}, this is {model!r}")
        missing = sorted({key for key in _STATE_KEYS if key not in get}
                         | {f"p.{name}" for name in definitions if f"p.{name}" not in get})
        if missing:
            raise ValueError(f"incomplete state, missing {missing}")
        parameters = {name: definition.validate(get[f"p.{name}"])
                      for name, definition in definitions.items()}
        inputs = np.asarray(get["s.inputs"], dtype=float).reshape(-1).tolist()
        outputs = np.asarray(get["s.outputs"], dtype=float).reshape(-1).tolist()
        if len(inputs) != n_inputs or len(outputs) != n_outputs:
            raise ValueError(f"{len(inputs)} inputs and {len(outputs)} outputs, this FMU has "
                             f"{n_inputs} and {n_outputs}")
        get["s.inputs"], get["s.outputs"], get["p"] = inputs, outputs, parameters
        return get

    def _restore(self, get: dict) -> None:
        parameters, inputs, outputs = get["p"], get["s.inputs"], get["s.outputs"]
        component = None
        if get["s.has_component"]:
            component = self._component
            if component is None or parameters != self._parameters:
                saved, self._parameters = self._parameters, parameters
                try:
                    component = self.component_class(**self._component_parameters())
                finally:
                    self._parameters = saved
            component.set_state({key[2:]: value for key, value in get.items()
                                 if key.startswith("c.")})
        self._parameters = parameters
        self._inputs.update(zip(self._input_names, inputs))
        self._outputs.update(zip(self._output_names, outputs))
        self._component = component
        self._initialized = bool(get["s.initialized"])
        self._in_initialization = bool(get["s.in_initialization"])
        self._start_time = float(get["s.start_time"])
        self._time = float(get["s.time"])
        self._component_current = bool(get["s.component_current"])
        self._inputs_changed = bool(get["s.inputs_changed"])
        self._failure = str(get["s.failure"]) if get["s.failed"] else None

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        buffer = io.BytesIO()
        np.savez(buffer, **state)
        return buffer.getvalue()

    @classmethod
    def _fmu_state_from_bytes(cls, data: bytes):
        """fmi2DeSerializeFMUstate (called on the class): the state, checked against this FMU
        (:meth:`_checked_state`).  Garbage, a truncated buffer or another FMU's state make the
        call answer fmi2Error with the cause (the native shim then frees the state and hands the
        host NULL); without the shim the returned state names the cause and fmi2SetFMUstate
        refuses it.  Never raises: an exception would be fmi2Fatal (see _guard_fmi_call)."""
        try:
            raw = bytes(data)
            # from the zip directory first: this FMU writes its states uncompressed, so arrays
            # that would take more than the buffer's own size are refused before they are read
            # (a few compressed MB that expand to GB); no object arrays
            from dem_core.io.ridgefile import npz_directory
            directory = npz_directory(io.BytesIO(raw), "the state")
            total = sum(size for _, _, size in directory.values())
            if total > 2 * len(raw) + 2**20:
                raise ValueError(f"its arrays would take {total:,} bytes, more than the "
                                 f"{len(raw):,} bytes of the serialized state")
            odd = [name for name, (dtype, _, _) in directory.items() if dtype.hasobject]
            if odd:
                raise ValueError(f"entry {odd[0]!r} holds Python objects")
            with np.load(io.BytesIO(raw), allow_pickle=False) as archive:
                state = {key: archive[key] for key in archive.files}
            cls._checked_state(state)
            return state
        except Exception as exc:
            message = (f"{cls._state_layout()[0]}: fmi2DeSerializeFMUstate refused: "
                       f"{len(data)} bytes that are not a serialized state of this FMU "
                       f"({type(exc).__name__}: {exc})")
            _LOGGER.error(message)
            _report_status(Fmi2Status.error, message=message)
            return {"s.format": np.array("invalid"), "s.error": np.array(message)}


#: Bookkeeping entries every state has (:meth:`ComponentSlave._get_fmu_state`).
_STATE_KEYS = ("s.initialized", "s.in_initialization", "s.start_time", "s.time", "s.failure",
               "s.failed", "s.component_current", "s.inputs_changed", "s.inputs", "s.outputs",
               "s.has_component")


#: References handed to pythonfmu's loader after a Python exception (see _guard_fmi_call).
_REFS_RELEASED_BY_PYTHONFMU: list = []


def _guard_fmi_call(method):
    """Wrap a slave method that pythonfmu's C++ layer calls.

    On a Python exception, pythonfmu 0.7.0 (``handle_py_exception`` in PySlaveInstance.cpp)
    answers fmi2Fatal and releases its references to the slave class, the slave instance and
    its log queue, but keeps the dangling pointers and releases them again in
    fmi2FreeInstance; the double release frees live objects and the interpreter crashes later
    in garbage collection.  Adding one reference to each before the exception propagates
    makes the two releases balance.
    """
    @functools.wraps(method)
    def guarded(self, *args):
        try:
            return method(self, *args)
        except BaseException:
            _REFS_RELEASED_BY_PYTHONFMU.append((type(self), self, self.log_queue))
            raise
    return guarded


for _name in ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
              "do_step", "terminate", "get_real", "get_integer", "get_boolean", "get_string",
              "set_real", "set_integer", "set_boolean", "set_string", "_get_fmu_state",
              "_set_fmu_state"):
    setattr(ComponentSlave, _name, _guard_fmi_call(getattr(ComponentSlave, _name)))
del _name


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("ice-ridge-dem")
    except Exception:
        return "0"



#: Resource file listing the Python folders the FMU adds (see the generated script).
ENVIRONMENT_FILE = "ridge_fmu_environment.txt"
#: Environment variable that replaces the recorded folders (os.pathsep-separated).
ENVIRONMENT_VARIABLE = "RIDGE_FMU_PYTHONPATH"
#: The helper library that makes a non-Python host's embedded interpreter work (Linux).
NATIVE_HELPER = "libridge_fmu_python.so"
#: Placeholder the slave writes as guid; build_fmu replaces it by a digest of the content.
GUID_PLACEHOLDER = "{00000000-0000-0000-0000-000000000000}"
#: Names inside resources/ that the build writes itself (user resources may not use them).
_RESERVED_RESOURCES = ("pythonfmu", "slavemodule.txt", ENVIRONMENT_FILE)


#: One extra reference to a slave script's module dict per execution of the script.
_SCRIPT_GLOBALS_REFS: list[dict] = []


def hold_script_globals(namespace: dict) -> None:
    """Keep the slave script's globals alive across repeated fmi2Instantiate calls.

    pythonfmu 0.7.0's loader (``findClass`` in PySlaveInstance.cpp) re-executes the script in
    the module's dict on every fmi2Instantiate and then releases one reference to that dict
    that it never owned (``PyModule_GetDict`` returns a borrowed reference).  The script's
    globals would then be freed on the second instance and the process would segfault.  The
    generated script calls this at module level, so each execution adds the one reference the
    loader later drops (a few bytes per instance).
    """
    _SCRIPT_GLOBALS_REFS.append(namespace)


