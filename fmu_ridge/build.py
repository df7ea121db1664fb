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
host may set them to files elsewhere before initialisation. The hull inputs start at the scene's
initial CG position and velocity (:func:`scene_input_start`), the DefaultExperiment runs the
scene's ``ship.max_time`` at :data:`DEFAULT_STEP`. The DEM state is the FMU state
(``canGetAndSetFMUstate``, ``canSerializeFMUstate``).
"""
from __future__ import annotations

import contextlib
import shutil
from pathlib import Path

__all__ = ["COMPONENT_PATH", "DEFAULT_STEP", "build_ridge_fmu", "scene_input_start"]

COMPONENT_PATH = "fmu_ridge.ridge_element:RidgeForceElement"

#: Communication step of the FMU's DefaultExperiment [s]: the default of `ridge ship --step`.
DEFAULT_STEP = 0.01


def scene_input_start(scene) -> dict[str, float]:
    """Start values of the hull inputs: the ship's initial CG position and velocity in the
    scene (level, at rest in rotation), so that the FMU run on its own starts where the scene
    starts, not with the hull at the origin inside the rubble."""
    x, y, z = scene.ship.initial_position
    vx, vy, vz = scene.ship.initial_velocity
    return {"hull.x": x, "hull.y": y, "hull.z": z, "hull.vx": vx, "hull.vy": vy, "hull.vz": vz}


def _scene_tables(scene_path: Path) -> dict:
    import tomllib
    with open(scene_path, "rb") as fh:
        return tomllib.load(fh)


def build_ridge_fmu(scene_path, ridge_path, output, *, model_identifier: str = "Ridge",
                    motion: str = "hermite", embed_code: bool = False) -> Path:
    """Write the ridge FMU for ``scene_path`` (a ship scene TOML, or a loaded
    :class:`dem_core.config.scene.Scene` read from one: its file in the resources, its engine settings,
    :data:`dem_core.config.scene.ENGINE_SETTINGS`, the start values of the parameters of the same names,
    so a scene with overridden settings needs no reading again) and ``ridge_path`` (its built
    ridge file) to ``output`` (a ``.fmu`` path, or a folder that gets ``<model_identifier>.fmu``);
    returns the FMU path. The scene, ridge and hull are checked first (one clear error, no file
    written). ``motion`` is the start value of the element's ``motion`` parameter;
    ``embed_code``: the FMU carries the project's code (:func:`models.fmu_build.build_fmu`)."""
    from dem_core.io.ridgefile import load_ridge
    from dem_core.config.scene import ENGINE_SETTINGS, Scene, load_scene, scene_toml
    from models.fmu_adapter import build_fmu
    from models.fmu_build import build_folder, single_interrupt
    from models.hull import write_hull
    from models.scene_hull import scene_hull

    from .ridge_element import MOTIONS

    if isinstance(scene_path, Scene):
        scene = scene_path
        if scene.source is None:
            raise ValueError("scene: the ridge FMU carries the scene's file (load it with "
                             "dem_core.config.scene.load_scene)")
        scene_path = scene.source
    else:
        scene = load_scene(scene_path)
    scene_path, ridge_path, output = Path(scene_path), Path(ridge_path), Path(output)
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
    with single_interrupt(), build_folder("ridge_fmu_res_") as work:
        write_hull(hull, work / "hull")
        tables.setdefault("ship", {})["hull"] = "hull"
        curves = ((tables["ship"], "open_water_curve", scene.ship.open_water_curve),
                  (tables["ship"].get("propeller", {}), "curve", scene.ship.propeller.curve))
        for table, key, value in curves:
            if value is not None:
                (work / "curves").mkdir(exist_ok=True)
                shutil.copy2(value, work / "curves" / Path(value).name)
                table[key] = f"curves/{Path(value).name}"
        (work / "scene.toml").write_text(
            scene_toml(tables, f"scene {scene.name} for the ridge FMU (file references point "
                               f"into the FMU's resources)"), encoding="utf-8")
        shutil.copy2(ridge_path, work / "ridge.npz")
        resources = [work / "scene.toml", work / "ridge.npz", work / "hull"]
        if (work / "curves").exists():
            resources.append(work / "curves")
        # build_fmu names the file after the identifier: built in a folder of its own next to
        # a target of another name, so that a <model_identifier>.fmu beside it is left alone
        # (it was replaced, then moved onto the target)
        staged = target.name != f"{model_identifier}.fmu"
        if staged:
            out_dir.mkdir(parents=True, exist_ok=True)
        with (build_folder(".ridge_fmu_", out_dir) if staged
              else contextlib.nullcontext(out_dir)) as build_dir:
            built = build_fmu(COMPONENT_PATH, build_dir, resources=resources,
                              parameter_defaults={"scene_file": "scene.toml",
                                                  "ridge_file": "ridge.npz",
                                                  "hull_dir": "hull", "motion": motion,
                                                  **{name: getattr(scene.ridge, name)
                                                     for name in ENGINE_SETTINGS}},
                              model_identifier=model_identifier,
                              input_start=scene_input_start(scene),
                              default_experiment=(0.0, scene.ship.max_time, DEFAULT_STEP),
                              embed_code=embed_code)
            if built != target:
                built.replace(target)
    return target
