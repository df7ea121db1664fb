"""Turn a :class:`models.component.Component` into an FMI 2.0 co-simulation FMU (pythonfmu).

The FMU is a thin shell around the very class the monolithic system runs:

* :func:`slave_script` generates a few-line pythonfmu script per component, with a module name
  and a slave class name unique to that component (``ship_fitted_ice_resistance_fmu.py``,
  class ``FittedIceResistanceFmu``).  FMUs loaded into one process share one Python
  interpreter, so two FMUs whose scripts had the same module name would collide.
* The script's class derives from :class:`ComponentSlave`, which registers one FMI variable per
  component signal and parameter and forwards ``do_step`` to ``Component.step``.
* :func:`build_fmu` runs ``pythonfmu.builder.FmuBuilder.build_FMU`` on that script and writes
  ``<out_dir>/<ComponentClass>.fmu`` atomically.

Runtime requirement: the FMU does NOT embed the ``models`` package; its script imports the
component from the ``ice-ridge-dem`` package installed in the Python environment that loads the
FMU (the same environment as the building one: fmpy, libcosimpy, or any FMI host that starts
pythonfmu's embedded interpreter on that environment).  This keeps one copy of the physics.

FMI mapping (variable order = value references):

* inputs  -> ``Real``, causality="input", variability="continuous", start = ``Variable.start``;
* outputs -> ``Real``, causality="output", variability="continuous", initial="calculated"
  (listed in ModelStructure/InitialUnknowns): they are computed by ``Component.initialize``
  from the parameters and the inputs set during initialisation mode;
* parameters -> ``Real``/``Integer``/``Boolean``/``String`` by ``Parameter.type``,
  causality="parameter", variability="fixed", initial="exact", start = default.  They can be
  set until ``exit_initialization_mode``;
* every unit is written as a ``unit`` attribute with a matching ``UnitDefinitions`` entry (with
  SI ``BaseUnit`` exponents where the unit string is recognised).

Errors.  A step the component refuses (``step`` returns False), or one that would output
NaN/inf, is answered with fmi2Discard; the outputs keep their last valid values and the reason
is logged; the instance stays usable (a master may retry with a smaller step).  Errors that
make the instance unusable -- a parameter outside its range, a parameter set after
initialisation, an output set, ``initialize`` or ``step`` raising -- are logged with
fmi2Error status naming the cause; from then on every ``do_step`` answers fmi2Discard (again
with the cause) and the outputs read NaN.  They are not raised as Python exceptions, because
pythonfmu 0.7.0 turns those into fmi2Fatal and then releases objects twice
(:func:`_guard_fmi_call` keeps an unexpected exception from crashing the interpreter right away).
pythonfmu 0.7.0 cannot return fmi2Error from a set/get call, hence the deferred Discard.
"""
from __future__ import annotations

import functools
import importlib
import logging
import math
import os
import re
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, ClassVar, Iterable
from xml.etree.ElementTree import Element, SubElement

from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real, String

from models.component import Component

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


def fmu_names(component_path: str) -> FmuNames:
    class_name = component_path.split(":")[-1]
    return FmuNames(class_name, f"ship_{_snake(class_name)}_fmu", f"{class_name}Fmu")


# --------------------------------------------------------------------------------------------
# units -> FMI UnitDefinitions
# --------------------------------------------------------------------------------------------
_BASE_EXPONENTS = {  # SI base-unit exponents (kg, m, s, A, K, mol, cd, rad) of known symbols
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "K": {"K": 1},
    "mol": {"mol": 1}, "cd": {"cd": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2}, "Pa": {"kg": 1, "m": -1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2}, "W": {"kg": 1, "m": 2, "s": -3},
    "Hz": {"s": -1}, "1": {},
}


def base_unit_exponents(unit: str) -> dict[str, int] | None:
    """SI exponents of a Modelica-style unit string ("N.m.s/rad", "m/s2"), None if unknown."""
    total: dict[str, int] = {}
    parts = unit.split("/")
    if len(parts) > 2 or not unit:
        return None
    for sign, part in zip((1, -1), parts):
        for token in part.split("."):
            match = re.fullmatch(r"([A-Za-z]+|1)(-?\d+)?", token)
            if not match or match.group(1) not in _BASE_EXPONENTS:
                return None
            power = int(match.group(2) or 1) * sign
            for base, exponent in _BASE_EXPONENTS[match.group(1)].items():
                total[base] = total.get(base, 0) + exponent * power
    return {k: v for k, v in total.items() if v}


# --------------------------------------------------------------------------------------------
# the slave
# --------------------------------------------------------------------------------------------
class ComponentSlave(Fmi2Slave):
    """Generic pythonfmu slave around one Component class (set ``component_path`` in a subclass).

    Lifecycle: parameters and inputs may be set after instantiation and in initialisation
    mode; ``exit_initialization_mode`` constructs the component with the parameters, copies
    the inputs in and calls ``initialize(start_time)``; each ``do_step`` copies the inputs in,
    calls ``step(t, dt)`` and copies the outputs out.
    """

    component_path: ClassVar[str] = ""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        cls = load_component(type(self).component_path)
        self.component_class = cls
        self.modelName = cls.__name__
        doc = (cls.__doc__ or "").strip().splitlines()
        self.description = cls.description or (doc[0] if doc else cls.__name__)
        self.author = "ice-ridge-dem"
        self.version = _package_version()
        self.copyright = None
        self.license = None

        self._parameter_defs = {p.name: p for p in cls.parameters}
        self._parameters = {p.name: p.default for p in cls.parameters}
        self._inputs = {name: float(var.start) for name, var in cls.signals("input")}
        self._outputs = {name: float(var.start) for name, var in cls.signals("output")}
        self._input_names = tuple(self._inputs)
        self._output_names = tuple(self._outputs)
        self._units: dict[str, str] = {}
        self._component: Component | None = None
        self._component_current = False  # True when _component reflects current params/inputs
        self._in_initialization = False
        self._initialized = False
        self._start_time = 0.0
        self._failure: str | None = None  # reason the instance is unusable, see _fail

        for name, var in cls.signals("input"):
            self._register(Real(name, start=float(var.start), causality=Fmi2Causality.input,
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
        for par in cls.parameters:
            fmi_type = types.get(par.type)
            if fmi_type is None:
                raise ValueError(f"{cls.__name__}: parameter {par.name!r} has unsupported type {par.type}")
            description = par.description or None
            if par.type in (float, int) and (math.isfinite(par.low) or math.isfinite(par.high)):
                description = f"{par.description} (allowed [{par.low}, {par.high}])".strip()
            self._register(fmi_type(par.name, causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                                    description=description,
                                    getter=self._parameter_getter(par.name),
                                    setter=self._parameter_setter(par.name)),
                           par.unit if fmi_type is Real else "")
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

    def _fail(self, reason: str) -> None:
        """Put the instance into the failed state.

        pythonfmu 0.7.0 turns a Python exception into fmi2Fatal and then mishandles its
        references (see :func:`_guard_fmi_call`), so foreseeable errors are not raised: the
        reason is logged with fmi2Error status, every later ``do_step`` answers fmi2Discard with
        the reason, and the outputs read NaN.  The first reason is kept.
        """
        if self._failure is None:
            self._failure = reason
        message = f"{self.modelName} ({self.instance_name}): {reason}"
        self.log(message, Fmi2Status.error)
        # pythonfmu drops FMU log messages of instances created with loggingOn=false; the
        # Python logger still reaches stderr (or the host application's handlers).
        _LOGGER.error(message)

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

    def get_real(self, vrs):
        getters = self._real_getters
        try:
            return [getters[vr]() for vr in vrs]
        except (IndexError, TypeError):
            self._fail(f"get_real: value references {list(vrs)} are not all Real variables")
            return [math.nan] * len(vrs)

    def set_real(self, vrs, values):
        setters = self._real_setters
        for vr, value in zip(vrs, values):
            setter = setters[vr] if 0 <= vr < len(setters) else None
            if setter is None:
                self._fail(f"set_real: value reference {vr} is not a Real variable")
                continue
            setter(value)

    # -- model description ------------------------------------------------------------------
    def to_xml(self, model_options=dict()) -> Element:
        root = super().to_xml(model_options)
        variables = root.find("ModelVariables")
        for scalar in variables:
            unit = self._units.get(scalar.get("name"))
            real = scalar.find("Real")
            if unit and real is not None:
                real.set("unit", unit)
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
            initial_unknowns = SubElement(structure, "InitialUnknowns")
            for unknown in outputs:
                SubElement(initial_unknowns, "Unknown", index=unknown.get("index"))
        return root

    # -- FMI calls --------------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start_time = float(start_time)
        self._component_current = False

    def enter_initialization_mode(self):
        self._in_initialization = True

    def exit_initialization_mode(self):
        if self._failure is None and not self._component_current:
            self._build_and_initialize()
        self._in_initialization = False
        self._initialized = True

    def _build_and_initialize(self):
        try:
            component = self.component_class(**self._parameters)
            for name in self._input_names:
                component[name] = self._inputs[name]
            component.initialize(self._start_time)
        except Exception as exc:  # e.g. a missing table file, non-finite initial inputs
            self._fail(f"initialisation failed: {type(exc).__name__}: {exc}")
            return
        values = component.values
        for name in self._output_names:
            self._outputs[name] = values[name]
        self._component = component
        self._component_current = True

    def do_step(self, current_time, step_size):
        if self._failure is not None:
            self.log(f"{self.modelName}: step refused, the instance failed earlier: "
                     f"{self._failure}", Fmi2Status.error)
            return False
        component = self._component
        if component is None or not self._initialized:
            self._fail("do_step called before exit_initialization_mode")
            return False
        values = component.values
        inputs = self._inputs
        for name in self._input_names:
            values[name] = inputs[name]
        try:
            accepted = component.step(current_time, step_size)
        except Exception as exc:
            self._fail(f"step from t={current_time} s by {step_size} s raised "
                       f"{type(exc).__name__}: {exc}")
            return False
        if not accepted:
            self.log(f"{self.modelName}: step from t={current_time} s by {step_size} s refused "
                     f"by the component; outputs keep their last values", Fmi2Status.discard)
            return False
        outputs = self._outputs
        for name in self._output_names:
            value = values[name]
            if not math.isfinite(value):
                self.log(f"{self.modelName}: step from t={current_time} s gave {name} = {value}; "
                         f"refused, outputs keep their last values", Fmi2Status.discard)
                return False
        for name in self._output_names:
            outputs[name] = values[name]
        return True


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
              "set_real", "set_integer", "set_boolean", "set_string"):
    setattr(ComponentSlave, _name, _guard_fmi_call(getattr(ComponentSlave, _name)))
del _name


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("ice-ridge-dem")
    except Exception:
        return "0"


# --------------------------------------------------------------------------------------------
# script generation and build
# --------------------------------------------------------------------------------------------
_SCRIPT = '''\
"""FMI 2.0 co-simulation slave of {path} (generated by models.fmu_adapter; do not edit).

A thin shell: it runs the very class the monolithic system runs, imported from the
`models` package of ice-ridge-dem, which must be installed in the Python environment
that loads this FMU.
"""
try:
    import models.fmu_adapter as _fmu_adapter
except ImportError as exc:  # pragma: no cover - only outside the project environment
    raise ImportError(
        "the {model} FMU needs the ice-ridge-dem package (its `models` package) installed in "
        "the Python environment that loads the FMU"
    ) from exc


_fmu_adapter.hold_script_globals(globals())


class {slave}(_fmu_adapter.ComponentSlave):
    component_path = "{path}"
'''


#: One extra reference to a slave script's module dict per execution of the script.
_SCRIPT_GLOBALS_REFS: list[dict] = []


def hold_script_globals(namespace: dict) -> None:
    """Keep the slave script's globals alive across repeated fmi2Instantiate calls.

    pythonfmu 0.7.0's loader (``findClass`` in PySlaveInstance.cpp) re-executes the script in
    the module's dict on every fmi2Instantiate and then releases one reference to that dict
    that it never owned (``PyModule_GetDict`` returns a borrowed reference).  A script whose
    module-level code creates no functions, like ours, then loses its globals on the second
    instance and the process segfaults.  The generated script calls this at module level, so
    each execution adds the one reference the loader later drops (a few bytes per instance).
    """
    _SCRIPT_GLOBALS_REFS.append(namespace)


def slave_script(component_path: str) -> str:
    """Source of the pythonfmu script for one component (module name: ``fmu_names().module``)."""
    load_component(component_path)
    names = fmu_names(component_path)
    return _SCRIPT.format(path=component_path, model=names.model_identifier, slave=names.slave_class)


def build_fmu(component_path: str, out_dir: str | Path) -> Path:
    """Build ``<out_dir>/<ComponentClass>.fmu`` for ``component_path`` and return its path.

    The FMU is written to a temporary file next to the target and renamed onto it only when
    the build succeeded, so a failed build leaves no partial file (and keeps an older FMU).
    """
    from pythonfmu.builder import FmuBuilder

    from dem_core.atomic import atomic_path  # build-time only: keeps numba out of FMU start-up

    names = fmu_names(component_path)
    script_text = slave_script(component_path)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out_dir {str(out_dir)!r} exists and is not a directory")
    target = out_dir / names.fmu_file
    with tempfile.TemporaryDirectory(prefix="ridge_fmu_src_") as src_dir:
        script = Path(src_dir) / f"{names.module}.py"
        script.write_text(script_text)
        try:
            with atomic_path(target) as tmp:
                FmuBuilder.build_FMU(script, dest=tmp)
                os.chmod(tmp, 0o666 & ~_current_umask())  # the temp file is created 0600
        finally:
            _forget_build_module(names.module, src_dir)
    return target


def _current_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _forget_build_module(module_name: str, src_dir: str) -> None:
    """pythonfmu's builder imports the script from its folder and leaves both in sys.path /
    sys.modules; drop them so a later load of the FMU imports the copy inside the FMU."""
    while src_dir in sys.path:
        sys.path.remove(src_dir)
    module = sys.modules.get(module_name)
    if module is not None and str(getattr(module, "__file__", "")).startswith(src_dir):
        del sys.modules[module_name]


def build_all_fmus(out_dir: str | Path, component_paths: Iterable[str] | None = None,
                   on_built: Callable[[str, Path], None] | None = None) -> list[Path]:
    """Build the FMU of every component in ``component_paths`` (default: the catalog
    ``models.fmu_catalog.SHIP_COMPONENTS``) into ``out_dir``; each file is written atomically.
    ``on_built(component_path, fmu_path)`` is called after each build (progress reporting)."""
    if component_paths is None:
        from models.fmu_catalog import SHIP_COMPONENTS

        component_paths = SHIP_COMPONENTS
    component_paths = list(component_paths)
    identifiers = [fmu_names(p).model_identifier for p in component_paths]
    duplicates = sorted({i for i in identifiers if identifiers.count(i) > 1})
    if duplicates:
        raise ValueError(f"component_paths: class names must be unique per FMU, repeated: {duplicates}")
    paths = []
    for component_path in component_paths:
        path = build_fmu(component_path, out_dir)
        paths.append(path)
        if on_built is not None:
            on_built(component_path, path)
    return paths
