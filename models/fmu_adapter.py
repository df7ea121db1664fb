"""Turn a :class:`models.component.Component` into an FMI 2.0 co-simulation FMU (pythonfmu).

One import for users of the FMU tooling; the code lives in four modules with one concern each:

* :mod:`models.fmu_runtime` -- what a host's FMU imports when it loads: the generic slave
  :class:`~models.fmu_runtime.ComponentSlave` (FMI mapping, feedthrough, errors, FMU state), the
  component lookup and names, the status channel to the native shim;
* :mod:`models.fmu_build` -- building: the slave script, pythonfmu's build, the deterministic
  archive (:func:`build_fmu`, :func:`build_all_fmus`);
* :mod:`models.fmu_native` -- the Linux binaries: the shim that is the FMU binary (FMI statuses
  pythonfmu gets wrong), pythonfmu's library bound to libpython, the shared helper (Python
  home, the exit handler that finalises the interpreter);
* :mod:`models.fmu_units` -- SI unit strings to FMI ``UnitDefinitions``.
"""
from __future__ import annotations

from models.fmu_build import (build_all_fmus, build_fmu, deterministic_zip,  # noqa: F401
                              environment_folders, slave_script)
from models.fmu_runtime import (DEFAULT_EXPERIMENT, ENVIRONMENT_FILE,  # noqa: F401
                                ENVIRONMENT_VARIABLE, GUID_PLACEHOLDER, INPUT_EXTRAPOLATION,
                                NATIVE_HELPER, STATE_FORMAT, STATE_VERSION, ComponentSlave,
                                FmuNames, adapter_parameters, fmu_names, hold_script_globals,
                                load_component)
from models.fmu_units import base_unit_exponents  # noqa: F401
