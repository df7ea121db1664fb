"""The hull and the hydrostatic table a ship scene asks for: the one place that chooses between
the shipped Table 9 hull, a parametric hull, a folder of convex parts and a mesh hull
(:mod:`models.hull`, :mod:`models.hull_mesh`), above both and above :mod:`models.hydrostatics`
so that none of them imports another back."""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

from dem_core.config.scene_fields import SceneError
from models.hull import (PART_NAMES, Hull, HullParameters, build_hull_parts, default_hull_dir,
                         load_hull)
from models.hull_mesh import scene_mesh_hull
from models.hydrostatics import HydrostaticTable, hull_table, scene_grids

__all__ = ["MESH_FIELDS", "scene_hull", "scene_table"]


#: [ship] fields that describe a mesh hull only (refused with any other hull: they would not act)
MESH_FIELDS = ("hull_units", "hull_forward_axis", "hull_up_axis", "hull_cg", "hull_waterline",
               "hull_concavity")


def scene_hull(ship) -> Hull:
    """The hull a ship scene asks for (``ship``: a scene's ``[ship]`` section, any object with
    the fields ``hull``, ``waterline_length``, ``beam``, ``hull_depth``, ``kg``,
    ``stem_angle_deg``, ``entrance_angle_deg``, ``subpart_count`` and the mesh fields
    :data:`MESH_FIELDS`).

    ``hull = "default"``: the shipped Table 9 hull when the scene's dimensions and angles are
    those it was built from, otherwise the parametric hull built from them (design draft as the
    shipped one: the Table 9 CG height puts the keel there); a folder: its convex OBJ parts
    (:func:`models.hull.load_hull`); a file: one closed mesh, checked and decomposed into convex parts
    (:func:`models.hull_mesh.scene_mesh_hull`). ``subpart_count``, when set, must be the part
    count of the parametric hull (5) or of the folder, and bounds a mesh's decomposition;
    the mesh fields are refused with a hull that is not a mesh (they would not act).
    """
    count = getattr(ship, "subpart_count", None)
    is_mesh = isinstance(ship.hull, (str, Path)) and str(ship.hull) != "default" \
        and Path(ship.hull).is_file()
    if not is_mesh:
        given = [name for name in MESH_FIELDS if getattr(ship, name, None) is not None]
        if given:
            raise SceneError(f"ship.{given[0]}: set, but ship.hull = {str(ship.hull)!r} is not a "
                             f"mesh file, so it has no effect (the mesh fields "
                             f"{', '.join(MESH_FIELDS)} describe a hull from one mesh); remove "
                             f"{'them' if len(given) > 1 else 'it'}")
    if is_mesh:
        return scene_mesh_hull(ship)
    if str(ship.hull) != "default":
        hull = load_hull(ship.hull)
        if count is not None and count != len(hull.parts):
            raise SceneError(f"ship.subpart_count = {count}, but the hull folder "
                             f"{str(ship.hull)!r} has {len(hull.parts)} parts "
                             f"({', '.join(p.name for p in hull.parts)}); give "
                             f"subpart_count = {len(hull.parts)} or remove the key")
        return hull
    if count is not None and count != len(PART_NAMES):
        raise SceneError(f"ship.subpart_count = {count}, but the parametric hull (ship.hull = "
                         f"\"default\") has {len(PART_NAMES)} parts ({', '.join(PART_NAMES)}); "
                         f"give subpart_count = {len(PART_NAMES)} or remove the key")
    defaults = HullParameters()
    params = HullParameters(length_wl=float(ship.waterline_length), beam=float(ship.beam),
                            depth=float(ship.hull_depth), kg=float(ship.kg),
                            design_draft=defaults.design_draft,
                            stem_angle_deg=float(ship.stem_angle_deg),
                            entrance_angle_deg=float(ship.entrance_angle_deg))
    same = all(getattr(params, f.name) == getattr(defaults, f.name) for f in fields(params)
               if f.name != "lcg")  # lcg is NaN (automatic) in both
    if same:
        return load_hull(default_hull_dir())
    return build_hull_parts(params)


def scene_table(ship, hull: Hull | None = None) -> tuple[HydrostaticTable, str]:
    """The hydrostatic table of a ship scene (``ship``: its ``[ship]`` section): the scene's
    own hull (:func:`scene_hull`, a mesh hull clipped as its mesh) on the grid of its
    ``hydrostatic_*`` fields (:func:`models.hydrostatics.scene_grids`); see
    :func:`models.hydrostatics.hull_table` for the file."""
    if hull is None:
        hull = scene_hull(ship)
    return hull_table(hull, *scene_grids(ship))
