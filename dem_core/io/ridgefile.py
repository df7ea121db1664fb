"""Ridge files: the state of a built ridge, saved once and reused by many punch / ship runs.

A ridge file is a NumPy ``.npz`` archive (SPEC §3) read with ``allow_pickle=False``. It holds

- ``format``          0-d unicode array, :data:`FORMAT_NAME`
- ``format_version``  0-d int64 array, :data:`FORMAT_VERSION`
- ``metadata``        0-d unicode array, a JSON object: at least ``scene`` (name) and ``seed``;
                      ``code_version`` is filled in on save; anything else JSON-serialisable
                      (e.g. ``creation``: achieved keel depth, porosity, simulated time).
- ``checksum``        0-d unicode array, sha256 (hex) over every other entry (name, dtype, shape,
                      bytes, in sorted name order), so a file changed after writing is refused.
- the per-body arrays of :data:`REQUIRED_ARRAYS` (N bodies) and optionally those of
  :data:`OPTIONAL_ARRAYS`. Geometry is flat, as in ``dem_core.engine.geometry``: body i owns
  ``vertices[vert_offset[i]:vert_offset[i+1]]`` (body frame, centroid at the origin) and
  ``triangles[tri_offset[i]:tri_offset[i+1]]`` (global vertex indices, outward).

Quaternions are (w, x, y, z), unit, body-to-world. ``inertia`` holds the principal moments about
the centroid, kg m², in the body frame. Writes are atomic; reading validates everything and stops
with one :class:`RidgeFileError` (a ValueError) naming the problem.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from dem_core.io.atomic import atomic_path

__all__ = ["BOND_ARRAYS", "FORMAT_NAME", "FORMAT_VERSION", "OPTIONAL_ARRAYS", "REQUIRED_ARRAYS",
           "RidgeData", "RidgeFileError", "load_ridge", "save_ridge", "RidgeMismatchError",
           "check_ridge_for_scene", "RIDGE_DEFINING_FIELDS"]

FORMAT_NAME = "ice-ridge-dem ridge"
FORMAT_VERSION = 1

# name: (dtype kind "f" float64 / "i" int64, shape with symbols N bodies, NV vertices,
#        NT triangles, N1 = N + 1; description with unit)
REQUIRED_ARRAYS: dict[str, tuple[str, tuple, str]] = {
    "position": ("f", ("N", 3), "centroid position, world frame, m"),
    "quaternion": ("f", ("N", 4), "orientation (w, x, y, z), unit, body to world"),
    "velocity": ("f", ("N", 3), "centroid velocity, m/s"),
    "angular_velocity": ("f", ("N", 3), "angular velocity, world frame, rad/s"),
    "mass": ("f", ("N",), "mass, kg"),
    "inertia": ("f", ("N", 3), "principal moments of inertia about the centroid, kg m^2"),
    "vert_offset": ("i", ("N1",), "start of each body's vertices in `vertices`"),
    "vertices": ("f", ("NV", 3), "vertices, body frame, centroid at the origin, m"),
    "tri_offset": ("i", ("N1",), "start of each body's triangles in `triangles`"),
    "triangles": ("i", ("NT", 3), "outward triangles, global vertex indices"),
    "density": ("f", ("N",), "material density, kg/m^3"),
    "young_modulus": ("f", ("N",), "Young's modulus, Pa"),
}
OPTIONAL_ARRAYS: dict[str, tuple[str, tuple, str]] = {
    "acceleration": ("f", ("N", 3), "centroid acceleration, m/s^2"),
    "angular_acceleration": ("f", ("N", 3), "angular acceleration, rad/s^2"),
    "n_edges": ("i", ("N",), "polygon edge count of each rubble piece"),
    "aabb": ("f", ("N", 3), "body-frame AABB size (x width, y length, z thickness), m"),
    "bond_body": ("i", ("K", 2), "the two rubble pieces of each intact freeze bond"),
    "bond_point": ("f", ("K", 2, 3), "each freeze bond's anchor on its first and its second "
                   "piece, world frame, m"),
    "bond_area": ("f", ("K",), "each freeze bond's area (its contact's A0 when it formed), m^2"),
    "bond_rotation": ("f", ("K", 4), "each freeze bond's second piece's rotation relative to "
                      "its first since the bond formed (w, x, y, z), unit, world frame"),
}
#: the freeze bonds' arrays (dem_core.engine.bonds): all or none
BOND_ARRAYS = ("bond_body", "bond_point", "bond_area", "bond_rotation")
_MAX_BONDS_PER_PIECE = 64   # a convex piece touches far fewer pieces than this
_HEADER = ("format", "format_version", "metadata", "checksum")
_POSITIVE = ("mass", "density", "young_modulus")


class RidgeFileError(ValueError):
    """A ridge file that cannot be used: the message names the file and the problem."""


@dataclass(frozen=True)
class RidgeData:
    """Contents of a ridge file: ``arrays`` by name (read-only) and ``metadata`` (dict)."""

    arrays: Mapping[str, np.ndarray]
    metadata: dict = field(default_factory=dict)
    format_version: int = FORMAT_VERSION

    @property
    def n_bodies(self) -> int:
        return int(self.arrays["mass"].shape[0])

    def __getattr__(self, name):
        arrays = object.__getattribute__(self, "arrays")
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)

    def body_vertices(self, i: int) -> np.ndarray:
        """Vertices (k, 3) of body i, body frame, m."""
        off = self.arrays["vert_offset"]
        return self.arrays["vertices"][off[i]:off[i + 1]]

    def body_triangles(self, i: int) -> np.ndarray:
        """Triangles of body i as indices into :meth:`body_vertices`."""
        off = self.arrays["tri_offset"]
        return self.arrays["triangles"][off[i]:off[i + 1]] - self.arrays["vert_offset"][i]


def _code_version() -> str:
    try:
        from importlib.metadata import version
        return version("ice-ridge-dem")
    except Exception:  # not installed (running from a source tree)
        return "unknown"


def _checksum(entries: Mapping[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for name in sorted(entries):
        arr = np.ascontiguousarray(entries[name])
        digest.update(name.encode())
        digest.update(b"\0" + arr.dtype.str.encode() + b"\0" + repr(arr.shape).encode() + b"\0")
        digest.update(arr.tobytes())
    return digest.hexdigest()


def _validate_arrays(arrays: Mapping[str, np.ndarray], where: str) -> None:
    """Check names, dtypes, shapes and the geometry index structure; raise RidgeFileError."""
    missing = [n for n in REQUIRED_ARRAYS if n not in arrays]
    if missing:
        raise RidgeFileError(f"{where}: missing array(s) {', '.join(missing)}")
    known = {**REQUIRED_ARRAYS, **OPTIONAL_ARRAYS}
    unknown = sorted(set(arrays) - set(known))
    if unknown:
        raise RidgeFileError(f"{where}: unknown array(s) {', '.join(unknown)}; allowed: "
                             f"{', '.join(known)}")
    mass = arrays["mass"]
    if mass.ndim != 1:
        raise RidgeFileError(f"{where}: array 'mass' must have shape (N,), got {mass.shape}")
    sizes = {"N": mass.shape[0], "N1": mass.shape[0] + 1,
             "NV": arrays["vertices"].shape[0] if arrays["vertices"].ndim == 2 else -1,
             "NT": arrays["triangles"].shape[0] if arrays["triangles"].ndim == 2 else -1,
             "K": arrays["bond_area"].shape[0] if "bond_area" in arrays
             and arrays["bond_area"].ndim == 1 else -1}
    present = [n for n in BOND_ARRAYS if n in arrays]
    if present and len(present) != len(BOND_ARRAYS):
        raise RidgeFileError(f"{where}: the freeze bonds need all of {', '.join(BOND_ARRAYS)}; "
                             f"found only {', '.join(present)}")
    for name, arr in arrays.items():
        kind, shape_sym, _ = known[name]
        expected_dtype = np.dtype(np.float64 if kind == "f" else np.int64)
        if arr.dtype != expected_dtype:
            raise RidgeFileError(f"{where}: array {name!r} has dtype {arr.dtype}, expected "
                                 f"{expected_dtype}")
        expected_shape = tuple(sizes[s] if isinstance(s, str) else s for s in shape_sym)
        if arr.shape != expected_shape:
            sym = "(" + ", ".join(map(str, shape_sym)) + ("," if len(shape_sym) == 1 else "") + ")"
            raise RidgeFileError(f"{where}: array {name!r} has shape {arr.shape}, expected {sym} "
                                 f"= {expected_shape} for N = {sizes['N']} bodies")
        if kind == "f" and not np.all(np.isfinite(arr)):
            raise RidgeFileError(f"{where}: array {name!r} contains non-finite values")
    for name in _POSITIVE:
        if np.any(arrays[name] <= 0):
            raise RidgeFileError(f"{where}: array {name!r} must be > 0 for every body")
    if np.any(arrays["inertia"] <= 0):
        raise RidgeFileError(f"{where}: array 'inertia' must be > 0 (principal moments)")
    norms = np.linalg.norm(arrays["quaternion"], axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-9):
        worst = int(np.argmax(np.abs(norms - 1.0)))
        raise RidgeFileError(f"{where}: array 'quaternion' must hold unit quaternions; body "
                             f"{worst} has norm {norms[worst]:.12g}")
    if present:
        body, area = arrays["bond_body"], arrays["bond_area"]
        if body.size and (body.min() < 0 or body.max() >= mass.shape[0]):
            raise RidgeFileError(f"{where}: array 'bond_body' must index the {mass.shape[0]} "
                                 "bodies")
        if np.any(body[:, 0] == body[:, 1]):
            raise RidgeFileError(f"{where}: array 'bond_body': a bond joins two different "
                                 "bodies")
        if np.any(area <= 0):
            raise RidgeFileError(f"{where}: array 'bond_area' must be > 0 for every bond")
        if np.any(np.abs(np.linalg.norm(arrays["bond_rotation"], axis=1) - 1.0) > 1e-9):
            raise RidgeFileError(f"{where}: array 'bond_rotation' must hold unit quaternions")
    for off_name, data_name in (("vert_offset", "vertices"), ("tri_offset", "triangles")):
        off = arrays[off_name]
        total = arrays[data_name].shape[0]
        if off[0] != 0 or off[-1] != total or np.any(np.diff(off) <= 0):
            raise RidgeFileError(f"{where}: array {off_name!r} must rise strictly from 0 to "
                                 f"{total} (len({data_name}))")
    vo, to, tri = arrays["vert_offset"], arrays["tri_offset"], arrays["triangles"]
    owner = np.repeat(np.arange(mass.shape[0]), np.diff(to))  # body of each triangle
    lo, hi = vo[owner][:, None], vo[owner + 1][:, None]
    if tri.size and (np.any(tri < lo) or np.any(tri >= hi)):
        bad = int(np.nonzero(np.any((tri < lo) | (tri >= hi), axis=1))[0][0])
        raise RidgeFileError(f"{where}: triangle {bad} of body {int(owner[bad])} uses a vertex "
                             "outside that body's vertex range")


def save_ridge(path, arrays: Mapping[str, np.ndarray], metadata: Mapping | None = None) -> Path:
    """Write a ridge file atomically; returns its path.

    ``arrays``: the :data:`REQUIRED_ARRAYS` (+ any :data:`OPTIONAL_ARRAYS`); float arrays are
    stored as float64 and index arrays as int64 (a lossless cast is required).
    ``metadata``: JSON-serialisable mapping with at least ``scene`` (str) and ``seed`` (int).
    """
    path = Path(path)
    stored = {}
    known = {**REQUIRED_ARRAYS, **OPTIONAL_ARRAYS}
    for name, value in arrays.items():
        arr = np.asarray(value)
        if name in known:
            target = np.dtype(np.float64 if known[name][0] == "f" else np.int64)
            if not np.can_cast(arr.dtype, target, casting="safe"):
                raise RidgeFileError(f"save_ridge: array {name!r} has dtype {arr.dtype}, which "
                                     f"does not convert losslessly to {target}")
            arr = arr.astype(target, copy=False)
        stored[name] = np.ascontiguousarray(arr)
    _validate_arrays(stored, "save_ridge")
    meta = dict(metadata or {})
    if not isinstance(meta.get("scene"), str) or not meta["scene"]:
        raise RidgeFileError("save_ridge: metadata['scene'] must be the scene name (string)")
    seed = meta.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise RidgeFileError(f"save_ridge: metadata['seed'] must be an integer >= 0, got {seed!r}")
    meta.setdefault("code_version", _code_version())
    try:
        meta_json = json.dumps(meta, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise RidgeFileError(f"save_ridge: metadata is not JSON-serialisable: {exc}") from None
    stored["format"] = np.array(FORMAT_NAME)
    stored["format_version"] = np.array(FORMAT_VERSION, dtype=np.int64)
    stored["metadata"] = np.array(meta_json)
    stored["checksum"] = np.array(_checksum(stored))
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:  # a file object: np.savez would append ".npz" to a name
            np.savez_compressed(fh, **stored)
            fh.flush()
            os.fsync(fh.fileno())
    return path


def _scalar(entries, name, kind, where):
    arr = entries.get(name)
    if arr is None:
        raise RidgeFileError(f"{where}: missing entry {name!r}; not a ridge file")
    if arr.shape != () or arr.dtype.kind != kind:
        raise RidgeFileError(f"{where}: entry {name!r} is malformed (dtype {arr.dtype}, shape "
                             f"{arr.shape})")
    return arr[()]


def npz_directory(path, where: str, error=ValueError,
                  unreadable: str = "unreadable or corrupted") -> dict:
    """{entry name: (dtype, shape, uncompressed bytes)} of an ``.npz`` read from its zip
    directory and each entry's npy header only, no array data (a file can then be refused
    before it allocates: an extra 3 GB array of zeros compresses to a few MB). ``error``: the
    exception class raised for an unreadable archive or header."""
    import zipfile

    from numpy.lib import format as npy_format
    out = {}
    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                if not info.filename.endswith(".npy"):
                    raise error(f"{where}: unexpected entry {info.filename!r} (an .npz holds "
                                f".npy arrays only)")
                with archive.open(info) as f:
                    version = npy_format.read_magic(f)
                    if version == (1, 0):
                        shape, _, dtype = npy_format.read_array_header_1_0(f)
                    elif version == (2, 0):
                        shape, _, dtype = npy_format.read_array_header_2_0(f)
                    else:
                        raise error(f"{where}: entry {info.filename!r}: npy format version "
                                    f"{version} not read here")
                out[info.filename[:-4]] = (dtype, tuple(shape), int(info.file_size))
    except error:
        raise
    except Exception as exc:  # zipfile.BadZipFile, a damaged header, ...
        raise error(f"{where}: {unreadable} ({type(exc).__name__}: {exc})") from None
    return out


def _check_directory(directory: dict, where: str) -> None:
    """Names, dtypes and shapes of a ridge file from its npz directory, before any array is
    read (the same messages as :func:`_validate_arrays`)."""
    for name, (dtype, _, _) in directory.items():
        if dtype.hasobject:
            raise RidgeFileError(f"{where}: unreadable or corrupted (array {name!r} holds "
                                 f"Python objects: refused without unpickling them)")
    if "format" not in directory:      # another .npz: say that first, not its arrays
        raise RidgeFileError(f"{where}: missing entry 'format'; not a ridge file")
    known = {**REQUIRED_ARRAYS, **OPTIONAL_ARRAYS}
    unknown = sorted(set(directory) - set(known) - set(_HEADER))
    if unknown:
        raise RidgeFileError(f"{where}: unknown array(s) {', '.join(unknown)}; allowed: "
                             f"{', '.join(known)}")
    for name in _HEADER:
        if name in directory and (directory[name][1] != ()
                                  or directory[name][2] > 16 * 2**20):
            raise RidgeFileError(f"{where}: entry {name!r} must be one small scalar, got shape "
                                 f"{directory[name][1]} ({directory[name][2]:,} bytes)")
    if any(n not in directory for n in ("mass", "vertices", "triangles")):
        return      # reported by _validate_arrays (missing array(s) ...)
    n = directory["mass"][1]
    if len(n) != 1:
        return
    from dem_core.engine.limits import MAX_PIECES
    if n[0] > MAX_PIECES:
        raise RidgeFileError(f"{where}: array 'mass' holds {n[0]:,} bodies, more than a run "
                             f"takes ({MAX_PIECES:,} pieces)")
    nv, nt = directory["vertices"][1], directory["triangles"][1]
    sizes = {"N": n[0], "N1": n[0] + 1, "NV": nv[0] if len(nv) == 2 else -1,
             "NT": nt[0] if len(nt) == 2 else -1}
    if "bond_area" in directory:
        k = directory["bond_area"][1]
        sizes["K"] = k[0] if len(k) == 1 else -1
        if sizes["K"] > _MAX_BONDS_PER_PIECE * n[0]:
            raise RidgeFileError(f"{where}: array 'bond_area' holds {sizes['K']:,} bonds, more "
                                 f"than {_MAX_BONDS_PER_PIECE} per piece")
    for name, (kind, shape_sym, _) in known.items():
        if name not in directory:
            continue
        expected = tuple(sizes[s] if isinstance(s, str) else s for s in shape_sym)
        if directory[name][1] != expected:
            sym = "(" + ", ".join(map(str, shape_sym)) + ("," if len(shape_sym) == 1 else "") + ")"
            raise RidgeFileError(f"{where}: array {name!r} has shape {directory[name][1]}, "
                                 f"expected {sym} = {expected} for N = {sizes['N']} bodies")


def load_ridge(path) -> RidgeData:
    """Read and fully validate a ridge file (``allow_pickle=False``); names, dtypes and shapes
    are checked from the npz directory and the npy headers before any array is read."""
    path = Path(path)
    where = f"ridge file {str(path)!r}"
    if not path.is_file():
        from dem_core.engine.errors import not_a_file
        raise RidgeFileError(f"{where}: {not_a_file(path)}")
    _check_directory(npz_directory(path, where, RidgeFileError), where)
    try:
        with np.load(path, allow_pickle=False) as npz:
            entries = {name: npz[name] for name in npz.files}
    except Exception as exc:  # zipfile.BadZipFile, zlib.error, EOFError, ValueError, ...
        # truncated archive, flipped bytes (zip CRC), object arrays (pickle refused), ...
        raise RidgeFileError(f"{where}: unreadable or corrupted ({type(exc).__name__}: {exc})"
                             ) from None
    name = str(_scalar(entries, "format", "U", where))
    if name != FORMAT_NAME:
        raise RidgeFileError(f"{where}: format is {name!r}, expected {FORMAT_NAME!r}")
    version = int(_scalar(entries, "format_version", "i", where))
    if version != FORMAT_VERSION:
        raise RidgeFileError(f"{where}: format_version {version} found, expected "
                             f"{FORMAT_VERSION} (written by another version of the code)")
    stored_sum = str(_scalar(entries, "checksum", "U", where))
    meta_json = str(_scalar(entries, "metadata", "U", where))
    arrays = {k: v for k, v in entries.items() if k not in _HEADER}
    _validate_arrays(arrays, where)  # specific messages first (missing array, shape, dtype)
    body = {k: v for k, v in entries.items() if k != "checksum"}
    if _checksum(body) != stored_sum:
        raise RidgeFileError(f"{where}: checksum mismatch, the file was changed or damaged "
                             "after it was written")
    try:
        metadata = json.loads(meta_json)
    except json.JSONDecodeError as exc:
        raise RidgeFileError(f"{where}: metadata is not valid JSON ({exc})") from None
    except RecursionError:
        from dem_core.engine.errors import too_deep
        raise RidgeFileError(too_deep(f"{where}: metadata")) from None
    if not isinstance(metadata, dict):
        raise RidgeFileError(f"{where}: metadata must be a JSON object")
    _check_metadata(metadata, where)
    for arr in arrays.values():
        arr.setflags(write=False)
    return RidgeData(arrays=arrays, metadata=metadata, format_version=version)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_metadata(metadata: dict, where: str) -> None:
    """RidgeFileError naming the entry when the metadata has the wrong shape for what reads it
    (a crafted ``scene_settings = {"ridge": 5}`` gave an AttributeError in the scene check):
    ``scene`` a name, ``seed`` an integer >= 0 (as :func:`save_ridge` writes them),
    ``scene_settings`` a table of sections (tables, or null for a section the scene lacks),
    ``creation``, ``profile``, ``study`` tables, the creation's figures numbers, nothing nested
    more than :data:`dem_core.engine.errors.MAX_NESTING` deep."""
    from dem_core.engine.errors import nesting_error

    def bad(entry, what, value):
        shown = repr(value)
        shown = shown if len(shown) <= 40 else shown[:37] + "..."
        return RidgeFileError(f"{where}: metadata {entry} must be {what}, got "
                              f"{type(value).__name__} {shown} (a damaged or crafted file)")
    deep = nesting_error(metadata)
    if deep:
        raise RidgeFileError(f"{where}: metadata: {deep} (a damaged or crafted file)")
    if "scene" in metadata and not isinstance(metadata["scene"], str):
        raise bad("'scene'", "the scene name (a string)", metadata["scene"])
    seed = metadata.get("seed", 0)
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise bad("'seed'", "an integer >= 0", seed)
    for entry in ("scene_settings", "creation", "profile", "study"):
        value = metadata.get(entry)
        if value is not None and not isinstance(value, dict):
            raise bad(f"{entry!r}", "a table (JSON object)", value)
    for section, table in (metadata.get("scene_settings") or {}).items():
        if section == "source":
            if table is not None and not isinstance(table, str):
                raise bad("'scene_settings.source'", "a path (string)", table)
        elif table is not None and not isinstance(table, dict):
            raise bad(f"'scene_settings.{section}'", "a table (JSON object) or null", table)
    creation = metadata.get("creation") or {}
    for key in ("keel_depth", "simulated_time", "target_keel_depth"):
        if creation.get(key) is not None and not _is_number(creation[key]):
            raise bad(f"'creation.{key}'", "a number", creation[key])
    if creation.get("terminated_by") is not None and not isinstance(creation["terminated_by"],
                                                                      str):
        raise bad("'creation.terminated_by'", "a string", creation["terminated_by"])


class RidgeMismatchError(RidgeFileError):
    """A valid ridge file that does not belong to the scene it is used with."""


# the scene values a ridge depends on (its geometry, material and placement): a ridge file is
# for a scene when these agree; the punch, ship, output and creation-length settings may differ
# (two punch scenes share one ridge)
RIDGE_DEFINING_FIELDS = ("ridge.*", "water.density", "scene.gravity")


def _ridge_defining_values(settings: Mapping) -> dict:
    values = {}
    for name in RIDGE_DEFINING_FIELDS:
        section, key = name.split(".")
        table = settings.get(section) or {}
        if key == "*":
            values.update({f"{section}.{k}": v for k, v in table.items()})
        elif key in table:
            values[name] = table[key]
    return values


def check_ridge_for_scene(scene, ridge: RidgeData, where) -> None:
    """RidgeMismatchError naming both scenes when ``ridge`` (read from ``where``) was built for
    another ridge than ``scene``'s (:data:`RIDGE_DEFINING_FIELDS` differ; a file without the
    scene settings in its metadata is not compared), or when its pieces lie nowhere near the
    structure's path: the punch's footprint (axis +- radius) outside the pieces' horizontal
    extent, or a structure's path across the ridge (a ship's y +- half beam: the ``ridge_path``
    of the scene's part, :class:`dem_core.config.scene.ScenePart`) missing the ridge's y extent."""
    import json
    stored = ridge.metadata.get("scene_settings")
    built_for = ridge.metadata.get("scene", "?")
    if isinstance(stored, Mapping):
        mine = _ridge_defining_values(json.loads(json.dumps(scene.to_dict(), default=str)))
        theirs = _ridge_defining_values(stored)
        differ = sorted(k for k in mine if k in theirs and mine[k] != theirs[k])
        if differ:
            shown = "; ".join(f"{k} = {theirs[k]!r} there, {mine[k]!r} here" for k in differ[:4])
            more = f" (and {len(differ) - 4} more)" if len(differ) > 4 else ""
            raise RidgeMismatchError(
                f"{where}: ridge file of scene {built_for!r}, whose ridge differs from scene "
                f"{scene.name!r}: {shown}{more}; refused (pass --force to use it anyway)")
    a = ridge.arrays
    radius = np.sqrt(np.maximum.reduceat(np.sum(a["vertices"] ** 2, axis=1),
                                         a["vert_offset"][:-1]))
    lo = np.min(a["position"][:, :2] - radius[:, None], axis=0)
    hi = np.max(a["position"][:, :2] + radius[:, None], axis=0)
    extent = (f"its {len(radius)} pieces lie in x [{lo[0]:.4g}, {hi[0]:.4g}] m, "
              f"y [{lo[1]:.4g}, {hi[1]:.4g}] m")
    r = scene.ridge
    if scene.punch is not None:
        p = scene.punch
        x = r.center_x if p.position_x is None else p.position_x
        y = 0.5 * r.length if p.position_y is None else p.position_y
        half = 0.5 * p.diameter
        if x + half < lo[0] or x - half > hi[0] or y + half < lo[1] or y - half > hi[1]:
            raise RidgeMismatchError(
                f"{where}: ridge file of scene {built_for!r} is nowhere near the punch of scene "
                f"{scene.name!r}: {extent}, the punch axis is at x = {x:.4g} m, y = {y:.4g} m "
                f"(radius {half:.4g} m); refused (pass --force to use it anyway)")
    crossing = getattr(scene.part, "ridge_path", None)   # a structure declared above the engine
    if crossing is not None:
        y, half, what, words = crossing()
        if y + half < lo[1] or y - half > hi[1]:
            raise RidgeMismatchError(
                f"{where}: ridge file of scene {built_for!r} is nowhere near {what} of scene "
                f"{scene.name!r}: {extent}, {words}; refused (pass --force to use it anyway)")
