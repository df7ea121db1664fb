"""The ship system in the Open Simulation Platform's libcosim (``libcosimpy``), from an
``OspSystemStructure.xml`` written for the same FMUs, parameters and connections as the fmpy
master's network (the one description of the system,
:meth:`ridge_cosim.ship_system.ShipSystem.network`).

libcosim's fixed-step algorithm is a Jacobi scheme: every FMU steps from the values exchanged at
the step start. The ridge FMU therefore runs with ``motion = constant_velocity`` and the ship
force elements with ``input_extrapolation = true`` (their outputs after a step are those at the
step end for the extrapolated ship state).
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from xml.etree.ElementTree import Element, ElementTree, SubElement, indent

import numpy as np

__all__ = ["OSP_NAMESPACE", "SSP_MASTER_ANNOTATION", "SSP_PARAMETER_SET", "ecos_command",
           "run_osp", "ssp_host_problems", "ssp_master_text", "write_osp_structure",
           "write_ssp"]

OSP_NAMESPACE = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"


def _value_element(parent, value) -> None:
    if isinstance(value, bool):
        SubElement(parent, "Boolean", value="true" if value else "false")
    elif isinstance(value, int):
        SubElement(parent, "Integer", value=str(value))
    elif isinstance(value, float):
        SubElement(parent, "Real", value=repr(value))
    else:
        SubElement(parent, "String", value=str(value))


def write_osp_structure(network, path, step: float) -> Path:
    """Write ``OspSystemStructure.xml`` for a :class:`ridge_cosim.master.Network` (instances,
    parameters, constant inputs, connections); FMU sources are written relative to the file's
    folder when they lie below it. Returns the path."""
    from dem_core.io.atomic import atomic_path
    path = Path(path)
    root = Element("OspSystemStructure", xmlns=OSP_NAMESPACE, version="0.1")
    SubElement(root, "StartTime").text = "0.0"
    SubElement(root, "BaseStepSize").text = repr(float(step))
    SubElement(root, "Algorithm").text = "fixedStep"
    simulators = SubElement(root, "Simulators")
    constants: dict[str, list] = {}
    for dst, var, value in network._constants:
        constants.setdefault(dst, []).append((var, float(value)))
    for name, inst in network.instances.items():
        source = Path(inst.path).resolve()
        try:
            source_text = os.path.relpath(source, path.parent.resolve())
        except ValueError:
            source_text = str(source)
        sim = SubElement(simulators, "Simulator", name=name, source=source_text,
                         stepSize=repr(float(step)))
        values = list(inst.parameters.items()) + constants.get(name, [])
        if values:
            initial = SubElement(sim, "InitialValues")
            for variable, value in values:
                node = SubElement(initial, "InitialValue", variable=variable)
                _value_element(node, value)
    connections = SubElement(root, "Connections")
    for src, src_var, dst, dst_var in network._links:
        conn = SubElement(connections, "VariableConnection")
        SubElement(conn, "Variable", simulator=src, name=src_var)
        SubElement(conn, "Variable", simulator=dst, name=dst_var)
    indent(root)
    with atomic_path(path) as tmp:
        ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
    return path


_SSP = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
        "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
        "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
        "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
        "ridge": "urn:ice-ridge-dem:ssp"}

#: The one name every component's parameter set carries in the SSP: ecos groups the sets by name
#: across components and applies one only when asked (``ecos simulate --parameterSet scene``).
SSP_PARAMETER_SET = "scene"
#: ``ssc:Annotation`` type of the master the file assumes (``ridge:Master``).
SSP_MASTER_ANNOTATION = "org.ice-ridge-dem.master"


def _ssv_value(parent, value, tag) -> None:
    if isinstance(value, bool):
        SubElement(parent, tag("ssv", "Boolean"), value="true" if value else "false")
    elif isinstance(value, int):
        SubElement(parent, tag("ssv", "Integer"), value=str(value))
    elif isinstance(value, float):
        SubElement(parent, tag("ssv", "Real"), value=repr(value))
    else:
        raise TypeError(f"SSP parameter value {value!r}: only Boolean, Integer and Real are "
                        f"written (OMSimulator drops ssv:String)")


def _same_start(var, value) -> bool:
    """Whether ``value`` is the FMU variable's own start value."""
    if var.start is None:
        return False
    if var.type == "String":
        return str(var.start) == str(value)
    if var.type == "Boolean":
        return str(var.start).lower() in ("true", "1") if value else \
            str(var.start).lower() in ("false", "0")
    try:
        return float(var.start) == float(value)
    except (TypeError, ValueError):
        return False


def ssp_master_text(coupling: str, extrapolation: bool = False) -> str:
    """What the SSP written for ``coupling`` assumes of its host, and what a host with the
    other coupling changes (the text of the ``ridge:Master`` annotation and of the system's
    description)."""
    if coupling == "gauss-seidel" or extrapolation:
        how = ("a Gauss-Seidel master stepping 'ship' first and handing the force elements its "
               "step-end state" if coupling == "gauss-seidel" else
               "a Jacobi master that extrapolates the inputs linearly to the step end")
        return (f"Written for {how}: ridge motion = hermite, force elements "
                f"input_extrapolation = false. A plain Jacobi host (ecos, OMSimulator oms-ma, "
                f"libcosim) runs it with a one-step lag: write it with "
                f"`ridge ship --mode cosim --coupling jacobi --ssp` (no --extrapolation, or "
                f"--mode osp; ridge motion = constant_velocity, input_extrapolation = true) "
                f"for such a host.")
    return ("Written for a Jacobi master (every FMU steps from the step-start values: ecos, "
            "OMSimulator oms-ma, libcosim): ridge motion = constant_velocity, force elements "
            "input_extrapolation = true. For a Gauss-Seidel master (ship first) write it with "
            "`ridge ship --mode cosim --coupling gauss-seidel --ssp` (motion = hermite, "
            "input_extrapolation = false).")


def write_ssp(network, path, *, name: str = "system", stop_time: float | None = None,
              step: float | None = None, coupling: str = "jacobi",
              extrapolation: bool = False) -> Path:
    """Write an SSP 1.0 archive (``.ssp``: ``SystemStructure.ssd`` plus the FMUs under
    ``resources/``) of a :class:`ridge_cosim.master.Network`: one component per instance with its
    connected variables as connectors (kind and type from the FMU's model description), its
    parameters and constant inputs as inline parameter values, the connections, and a default
    experiment (0 to ``stop_time`` s; SSP 1.0 has no communication step: the host chooses it).
    For SSP hosts (ecos, OMSimulator); written atomically. Returns the path.

    * Every component's parameter set is named :data:`SSP_PARAMETER_SET` (``scene``): ecos
      applies it with ``ecos simulate --path F.ssp --stepSize H --parameterSet scene``.
    * No ``ssv:String`` (OMSimulator drops them): a string value must be the FMU's own start
      value (:func:`ridge_cosim.ship_run.build_ship_fmus` builds them so; the ridge's ``motion``) and is
      left out; another string is refused (ValueError).
    * The root system carries OMSimulator's ``org.openmodelica`` annotation (a weakly coupled
      system with its fixed-step master ``oms-ma`` at ``step``; OMSimulator refuses a system
      without one) and :data:`SSP_MASTER_ANNOTATION`: the coupling the FMU settings assume
      (``coupling``, ``extrapolation``: the master extrapolates the inputs) and what to change
      for the other one (:func:`ssp_master_text`, also the system's description).
    """
    import zipfile

    from fmpy import read_model_description

    from dem_core.io.atomic import atomic_path
    path = Path(path)
    if coupling not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"coupling: {coupling!r} must be 'gauss-seidel' or 'jacobi'")

    def tag(prefix, local):
        return f"{{{_SSP[prefix]}}}{local}"

    from xml.etree.ElementTree import register_namespace, tostring
    for prefix, uri in _SSP.items():
        register_namespace(prefix, uri)
    master_text = ssp_master_text(coupling, extrapolation)
    root = Element(tag("ssd", "SystemStructureDescription"), version="1.0", name=name)
    system = SubElement(root, tag("ssd", "System"), name=name, description=master_text)
    elements = SubElement(system, tag("ssd", "Elements"))
    used: dict[str, set] = {n: set() for n in network.instances}
    for src, src_var, dst, dst_var in network._links:
        used[src].add(src_var)
        used[dst].add(dst_var)
    constants: dict[str, list] = {}
    for dst, var, value in network._constants:
        constants.setdefault(dst, []).append((var, float(value)))
    sources = {}
    for inst_name, inst in network.instances.items():
        fmu = Path(inst.path)
        source = f"resources/{fmu.name}"
        sources[source] = fmu
        md = read_model_description(str(fmu))
        variables = {v.name: v for v in md.modelVariables}
        component = SubElement(elements, tag("ssd", "Component"), name=inst_name, source=source,
                               type="application/x-fmu-sharedlibrary")
        connectors = SubElement(component, tag("ssd", "Connectors"))
        for var_name in sorted(used[inst_name]):
            var = variables[var_name]
            connector = SubElement(connectors, tag("ssd", "Connector"), name=var_name,
                                   kind=var.causality)
            SubElement(connector, tag("ssc", var.type))
        values = []
        for var_name, value in list(inst.parameters.items()) + constants.get(inst_name, []):
            if isinstance(value, str):
                var = variables.get(var_name)
                if var is None or not _same_start(var, value):
                    raise ValueError(
                        f"SSP: {inst_name}.{var_name} = {value!r} is a string that is not the "
                        f"FMU's start value ({getattr(var, 'start', None)!r}); OMSimulator drops "
                        f"ssv:String parameters: build the FMU with that start value")
                continue     # the FMU's own start value: nothing to set
            values.append((var_name, value))
        if values:
            bindings = SubElement(component, tag("ssd", "ParameterBindings"))
            binding = SubElement(bindings, tag("ssd", "ParameterBinding"))
            holder = SubElement(binding, tag("ssd", "ParameterValues"))
            parameter_set = SubElement(holder, tag("ssv", "ParameterSet"), version="1.0",
                                       name=SSP_PARAMETER_SET)
            parameters = SubElement(parameter_set, tag("ssv", "Parameters"))
            for var_name, value in values:
                parameter = SubElement(parameters, tag("ssv", "Parameter"), name=var_name)
                _ssv_value(parameter, value, tag)
    connections = SubElement(system, tag("ssd", "Connections"))
    for src, src_var, dst, dst_var in network._links:
        SubElement(connections, tag("ssd", "Connection"), startElement=src,
                   startConnector=src_var, endElement=dst, endConnector=dst_var)
    annotations = SubElement(system, tag("ssd", "Annotations"))
    oms = SubElement(annotations, tag("ssc", "Annotation"), type="org.openmodelica")
    info = SubElement(SubElement(oms, tag("oms", "Annotations")),
                      tag("oms", "SimulationInformation"))
    SubElement(info, tag("oms", "FixedStepMaster"), description="oms-ma",
               stepSize=repr(float(step if step is not None else 0.01)),
               absoluteTolerance="0.0001", relativeTolerance="0.0001")
    ours = SubElement(annotations, tag("ssc", "Annotation"), type=SSP_MASTER_ANNOTATION)
    master = SubElement(ours, tag("ridge", "Master"), coupling=coupling,
                        inputExtrapolation="true" if extrapolation else "false",
                        parameterSet=SSP_PARAMETER_SET,
                        **({"order": "ship first"} if coupling == "gauss-seidel" else {}),
                        **({"stepSize": repr(float(step))} if step is not None else {}))
    master.text = master_text
    experiment = {"startTime": "0.0"}
    if stop_time is not None:
        experiment["stopTime"] = repr(float(stop_time))
    SubElement(root, tag("ssd", "DefaultExperiment"), **experiment)
    indent(root)
    text = b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root)
    problems = ssp_host_problems(text)
    if problems:      # a bug here, not the user's: nothing is written
        raise RuntimeError("SSP: the SystemStructure.ssd written would not run as written in "
                           "the SSP hosts: " + "; ".join(problems))
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("SystemStructure.ssd", text)
            for source, fmu in sources.items():
                archive.write(fmu, source)
    return path


def ssp_host_problems(ssd: bytes | str) -> list[str]:
    """What in a ``SystemStructure.ssd`` would make ecos or OMSimulator run it other than as
    written (empty: nothing found): ecos reads the elements by their literal prefixed names
    (``ssd:``, ``ssv:``, ``ssc:``, with pugixml: other prefixes for the same namespaces are not
    seen), groups parameter sets by name and applies one only when named (all sets must carry
    :data:`SSP_PARAMETER_SET`); OMSimulator refuses a root system without its
    ``org.openmodelica`` annotation and drops ``ssv:String`` values; and the file must state
    its master (:data:`SSP_MASTER_ANNOTATION`)."""
    import re
    from xml.etree.ElementTree import fromstring

    raw = ssd.decode("utf-8") if isinstance(ssd, bytes) else ssd
    problems = []
    for prefix in ("ssd", "ssc", "ssv"):
        declared = re.search(rf'xmlns:{prefix}="([^"]*)"', raw)
        if declared is None or declared.group(1) != _SSP[prefix]:
            if prefix != "ssv" or "ParameterSet" in raw:
                problems.append(f"the prefix {prefix}: is not bound to {_SSP[prefix]} on the "
                                f"root (ecos reads the literal prefixed names)")
    root = fromstring(raw)
    ns = _SSP
    names = {s.get("name") for s in root.iter(f"{{{_SSP['ssv']}}}ParameterSet")}
    if names - {SSP_PARAMETER_SET}:
        problems.append(f"parameter sets named {sorted(names - {SSP_PARAMETER_SET})}, not "
                        f"{SSP_PARAMETER_SET!r} (ecos applies one name)")
    if root.find(".//ssv:String", ns) is not None:
        problems.append("an ssv:String parameter (OMSimulator drops it)")
    system = root.find("ssd:System", ns)
    if system is None or system.find("ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/"
                                     "oms:Annotations/oms:SimulationInformation/"
                                     "oms:FixedStepMaster", ns) is None:
        problems.append("no org.openmodelica FixedStepMaster annotation on the root system "
                        "(OMSimulator refuses it)")
    if system is None or system.find(f"ssd:Annotations/ssc:Annotation"
                                     f"[@type='{SSP_MASTER_ANNOTATION}']/ridge:Master",
                                     ns) is None:
        problems.append(f"no {SSP_MASTER_ANNOTATION} annotation (the master it assumes)")
    return problems


def ecos_command(ssp, step: float, stop_time: float) -> str:
    """The ``ecos`` command line (ecospy's CLI) that runs an SSP written by :func:`write_ssp`
    with its parameter set applied."""
    return (f"ecos simulate --path {ssp} --stepSize {step:g} --stopTime {stop_time:g} "
            f"--parameterSet {SSP_PARAMETER_SET}")


def _quiet_libcosim() -> None:
    """libcosim logs every FMU load and FMI call at debug level to stdout by default (mixed into
    the CLI's output); keep its warnings and errors (an FMU refusing a step names the cause)."""
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.WARNING)


def run_osp(network, step: float, end_time: float, recorded: list[str], work_dir, *,
            progress=None, stop=None):
    """Run a ship system in libcosim at the fixed ``step`` (s) until ``end_time`` (s):
    ``network``, the system over its FMUs (:meth:`ridge_cosim.ship_system.ShipSystem.network` of a
    Jacobi description: every parameter there, the ridge's engine settings and its loads and
    maps files among them, becomes an initial value of the ``OspSystemStructure.xml``); returns
    ({"time": ..., signal: ...}, statistics). ``stop(row)`` ends the run early."""
    import time as _time

    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    from .master import split_signal
    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    config = write_osp_structure(network, work_dir / "OspSystemStructure.xml", step)
    wall0 = _time.perf_counter()
    _quiet_libcosim()
    execution = CosimExecution.from_osp_config_file(str(config))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    index = {info.name.decode() if isinstance(info.name, bytes) else info.name: info.index
             for info in execution.slave_infos()}
    vrs = {}
    for name, inst in network.instances.items():
        md = read_model_description(inst.path)
        vrs[name] = {v.name: v.valueReference for v in md.modelVariables}
    plan = [(index[n], vrs[n][v]) for n, v in (split_signal(s) for s in recorded)]

    def sample(t):
        return [t] + [observer.last_real_values(i, [vr])[0] for i, vr in plan]

    steps = int(math.floor(end_time / step + 1e-9))
    # libcosim initialises in its first step, so the rows start after it (no row at t = 0)
    rows = []
    for k in range(steps):
        if not execution.step():
            raise RuntimeError(f"libcosim: the step from t = {k * step} s failed (an FMU "
                               f"refused it; its log names the cause)")
        t = (k + 1) * step
        rows.append(sample(t))
        if progress is not None:
            progress(t)
        if stop is not None and stop(dict(zip(recorded, rows[-1][1:]))):
            break
    wall = _time.perf_counter() - wall0
    execution.stop()
    data = np.asarray(rows, dtype=float)
    results = {key: data[:, i].copy() for i, key in enumerate(["time"] + recorded)}
    return results, dict(accepted_steps=len(rows), rejected_steps=0, wall_s=wall,
                         osp_config=str(config))


def run_ecco(scene, fmu_paths: dict, step: float, end_time: float, recorded: list[str], *,
             tolerance: float = 1e-4, min_step: float | None = None,
             max_step: float | None = None, progress=None, stop=None):
    """The same system under libcosim's ECCO algorithm (energy-conservation-based coupling
    error control, Sadjina & Pedersen 2020), with one power bond: the ship's surge velocity
    (ship ``state.vx`` → ridge ``hull.vx``) against the ridge's surge force (ridge
    ``force.fx`` → ship ``ridge.fx``). ``step`` is the first step; returns (results, stats)."""
    import time as _time

    from fmpy import read_model_description
    from libcosimpy.CosimAlgorithm import CosimAlgorithm, EccoParams
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    from .master import split_signal
    from .ship_system import describe_ship_system
    network = describe_ship_system(scene, coupling="jacobi").network(fmu_paths)
    params = EccoParams(step_size=step, min_step_size=min_step or step / 100,
                        max_step_size=max_step or step * 10, abs_tolerance=tolerance,
                        rel_tolerance=tolerance)
    algorithm = CosimAlgorithm.create_ecco_algorithm(params)
    _quiet_libcosim()
    execution = CosimExecution.from_algorithm(algorithm)
    index, vrs = {}, {}
    for name, inst in network.instances.items():
        index[name] = execution.add_local_slave(CosimLocalSlave(fmu_path=str(inst.path),
                                                                instance_name=name))
        md = read_model_description(inst.path)
        vrs[name] = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
        for variable, value in inst.parameters.items():
            vr, kind = vrs[name][variable]
            setter = {"Real": execution.real_initial_value,
                      "Integer": execution.integer_initial_value,
                      "Boolean": execution.boolean_initial_value}.get(kind,
                                                                      execution.string_initial_value)
            setter(index[name], vr, value)
    for dst, var, value in network._constants:
        execution.real_initial_value(index[dst], vrs[dst][var][0], value)
    for src, src_var, dst, dst_var in network._links:
        execution.connect_real_variables(index[src], vrs[src][src_var][0], index[dst],
                                         vrs[dst][dst_var][0])
    if "ridge" in index:
        algorithm.add_power_bond(index["ship"], vrs["ship"]["state.vx"][0],
                                 vrs["ship"]["ridge.fx"][0], index["ridge"],
                                 vrs["ridge"]["force.fx"][0], vrs["ridge"]["hull.vx"][0])
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    plan = [(index[n], vrs[n][v][0]) for n, v in (split_signal(s) for s in recorded)]
    rows = []
    wall0 = _time.perf_counter()
    t = 0.0
    while t < end_time - 1e-9:
        if not execution.step():
            raise RuntimeError(f"libcosim ECCO: the step from t = {t} s failed")
        t = execution.status().current_time * 1e-9
        rows.append([t] + [observer.last_real_values(i, [vr])[0] for i, vr in plan])
        if progress is not None:
            progress(t)
        if stop is not None and stop(dict(zip(recorded, rows[-1][1:]))):
            break
    execution.stop()
    data = np.asarray(rows, dtype=float)
    results = {key: data[:, i].copy() for i, key in enumerate(["time"] + recorded)}
    return results, dict(accepted_steps=len(rows), rejected_steps=0,
                         wall_s=_time.perf_counter() - wall0)
