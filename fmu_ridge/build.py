"""Build the self-contained ridge FMU (``ridge fmu SCENE.toml --ridge RIDGE.npz -o Ridge.fmu``).

The FMU is :class:`fmu_ridge.ridge_element.RidgeForceElement` behind the generic pythonfmu slave
of :mod:`models.fmu_adapter`; its ``resources`` folder holds everything the element reads:

* ``scene.toml`` — the scene, rewritten with its file references (hull folder, curve CSVs)
  pointing into the resources;
* ``ridge.npz`` — the built ridge file;
* ``hull/`` — the hull's convex OBJ parts and ``hull_parts.txt`` (the scene's hull: the shipped
  Table 9 hull, the parametric hull of the scene's dimensions, or the user's OBJ folder);
* ``curves/`` — CSV files the scene names (open-water and propeller curves), if any.

The parameters ``scene_file``, ``ridge_file`` and ``hull_dir`` start at those relative names; a
host may set them to files elsewhere before initialisation. The DEM state is the FMU state
(``canGetAndSetFMUstate``, ``canSerializeFMUstate``).
"""
from __future__ import annotations

import json
import math
import shutil
import tempfile
from pathlib import Path

__all__ = ["COMPONENT_PATH", "build_ridge_fmu", "scene_toml"]

COMPONENT_PATH = "fmu_ridge.ridge_element:RidgeForceElement"
_PATH_FIELDS = (("ship", "hull"), ("ship", "open_water_curve"), ("ship.propeller", "curve"))


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"scene value {value!r} cannot be written to TOML")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ValueError(f"scene value {value!r} of type {type(value).__name__} has no TOML form")


def scene_toml(tables: dict) -> str:
    """TOML text of a scene's tables ({section: {key: value}}, ``ship.propeller`` as a dotted
    section name); values: numbers, booleans, strings and lists of them."""
    lines = []
    for section, table in tables.items():
        lines.append(f"[{section}]")
        for key, value in table.items():
            lines.append(f"{key} = {_toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


def _scene_tables(scene_path: Path) -> dict:
    import tomllib
    with open(scene_path, "rb") as fh:
        data = tomllib.load(fh)
    tables = {}
    for section, table in data.items():
        if not isinstance(table, dict):
            raise ValueError(f"{scene_path}: top-level key {section!r} is not a section")
        nested = {k: v for k, v in table.items() if isinstance(v, dict)}
        tables[section] = {k: v for k, v in table.items() if not isinstance(v, dict)}
        for name, sub in nested.items():
            tables[f"{section}.{name}"] = dict(sub)
    return tables


def build_ridge_fmu(scene_path, ridge_path, output, *, model_identifier: str = "Ridge",
                    motion: str = "hermite") -> Path:
    """Write the ridge FMU for ``scene_path`` (a ship scene TOML) and ``ridge_path`` (its built
    ridge file) to ``output`` (a ``.fmu`` path, or a folder that gets ``<model_identifier>.fmu``);
    returns the FMU path. The scene, ridge and hull are checked first (one clear error, no file
    written). ``motion`` is the start value of the element's ``motion`` parameter."""
    from dem_core.ridgefile import load_ridge
    from dem_core.scene import load_scene
    from models.fmu_adapter import build_fmu
    from models.hull import scene_hull, write_hull

    from .ridge_element import MOTIONS

    scene_path, ridge_path, output = Path(scene_path), Path(ridge_path), Path(output)
    scene = load_scene(scene_path)
    if scene.ship is None:
        raise ValueError(f"scene.kind: {scene.kind!r} in {str(scene_path)!r}; the ridge FMU needs "
                         f"a ship scene")
    load_ridge(ridge_path)  # refuses a damaged file before anything is built
    if motion not in MOTIONS:
        raise ValueError(f"motion: {motion!r} must be one of {list(MOTIONS)}")
    hull = scene_hull(scene.ship)
    if output.suffix == ".fmu":
        out_dir, target = output.parent, output
    else:
        out_dir, target = output, output / f"{model_identifier}.fmu"
    if target.exists() and target.is_dir():
        raise ValueError(f"-o: {str(target)!r} is a folder")
    tables = _scene_tables(scene_path)
    with tempfile.TemporaryDirectory(prefix="ridge_fmu_res_") as work:
        work = Path(work)
        write_hull(hull, work / "hull")
        tables.setdefault("ship", {})["hull"] = "hull"
        for section, key in _PATH_FIELDS[1:]:
            value = getattr(scene.ship if section == "ship" else scene.ship.propeller,
                            "open_water_curve" if key == "open_water_curve" else "curve")
            if value is not None:
                (work / "curves").mkdir(exist_ok=True)
                shutil.copy2(value, work / "curves" / Path(value).name)
                tables[section][key] = f"curves/{Path(value).name}"
        (work / "scene.toml").write_text(scene_toml(tables), encoding="utf-8")
        shutil.copy2(ridge_path, work / "ridge.npz")
        resources = [work / "scene.toml", work / "ridge.npz", work / "hull"]
        if (work / "curves").exists():
            resources.append(work / "curves")
        built = build_fmu(COMPONENT_PATH, out_dir, resources=resources,
                          parameter_defaults={"scene_file": "scene.toml",
                                              "ridge_file": "ridge.npz",
                                              "hull_dir": "hull", "motion": motion},
                          model_identifier=model_identifier)
    if built != target:
        built.replace(target)
    return target
