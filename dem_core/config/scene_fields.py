"""The declaration vocabulary of scene fields: each TOML key of a scene is declared once, as a
field of its section's dataclass in :mod:`dem_core.config.scene` (as a Modelica parameter declaration
carries its unit, bounds and description), for example

    @section("ridge")
    class RidgeParams:
        keel_height: float = real("m", REQUIRED, "keel depth below the waterline",
                                  **POS, physical=(1e-3, 100.0))

:func:`section` makes the class a frozen, keyword-only dataclass and derives from those fields
the :class:`FieldSpec` of every key (``cls.FIELDS``): name, kind, SI unit, allowed range (the
field's own bound tightened by its physical range), default and description. Validation
(:func:`section_values`) and the generated reference read the FieldSpecs, nothing else.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["FieldSpec", "NONNEG", "POS", "REQUIRED", "SceneError", "choice", "effect_list",
           "fail", "filepath", "flag", "fmt", "integer", "real", "section", "section_values",
           "string", "type_name", "vec3"]


class SceneError(ValueError):
    """Invalid scene file: the message names the field path, its unit and the allowed range.
    Raised by :func:`fail` for one field's value, it also carries that message's parts:
    ``path`` (e.g. "ridge.frac"), ``detail`` (the problem, expected type, range and unit) and
    ``description`` (the field's), for a caller that names the value as its user typed it."""

    def __init__(self, message: str, *, path: str | None = None, detail: str | None = None,
                 description: str | None = None):
        super().__init__(message)
        self.path, self.detail, self.description = path, detail, description


REQUIRED = object()  # default marker: the key must be given
_REQUIRED = REQUIRED

POS = dict(low=0.0, low_open=True)   # > 0
NONNEG = dict(low=0.0)               # >= 0


@dataclass(frozen=True)
class FieldSpec:
    """One accepted scene key.

    kind: "float", "int", "str", "bool", "choice", "vec3", "effects", "path".
    low/high: numeric bounds (None = unbounded); low_open/high_open: bound excluded. These are
    the bounds checked: the field's own bound tightened by its physical range (``physical``,
    the declared (low, high) magnitudes that keep nonsense out of the engine).
    For "path" fields the value "default" is kept as is; other strings are resolved against the
    scene file's folder and must exist.
    """

    section: str
    name: str
    kind: str
    unit: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple = ()
    optional: bool = False  # default None = "not given" (meaning in the description)
    physical: tuple | None = None  # declared physical range (low, high), in the field's unit
    folder: bool = False  # a "path" field that may also name a folder (else a regular file)

    @property
    def path(self) -> str:
        return f"{self.section}.{self.name}"

    @property
    def required(self) -> bool:
        return self.default is _REQUIRED

    def range_text(self) -> str:
        if self.kind == "choice":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "effects":
            from dem_core.engine.effects import EFFECTS
            return "list of distinct names from: " + ", ".join(EFFECTS)
        if self.kind == "bool":
            return "true or false"
        if self.kind == "path":
            return '"default" or an existing path (relative to the scene file)'
        if self.kind == "str":
            return "non-empty string"
        if self.low is None and self.high is None:
            return "any finite number"
        lo = "-inf" if self.low is None else fmt(self.low)
        hi = "inf" if self.high is None else fmt(self.high)
        left = "(" if (self.low is None or self.low_open) else "["
        right = ")" if (self.high is None or self.high_open) else "]"
        text = f"{left}{lo}, {hi}{right}"
        return ("each component in " + text) if self.kind == "vec3" else text

    def default_text(self) -> str:
        if self.required:
            return "required"
        if self.default is None:
            return "not set"
        if isinstance(self.default, str):
            return repr(self.default)
        if isinstance(self.default, (tuple, list)):
            return "[" + ", ".join(fmt(v) if not isinstance(v, str) else repr(v)
                                   for v in self.default) + "]"
        return fmt(self.default)


def fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


# -- declarations: one call per field -----------------------------------------------------------
def _declare(kind, unit, default, description, *, added_later=False, **spec):
    """A dataclass field carrying the key's declaration (completed by :func:`section`).

    ``added_later``: a key added after checkpoints existed; at its default it is left out of
    scene fingerprints (dem_core.io.checkpoint), so those checkpoints stay valid."""
    meta = {"scene_field": dict(kind=kind, unit=unit, default=default, description=description,
                                **spec)}
    if added_later:
        meta["fingerprint_omits_default"] = True
    if default is REQUIRED:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def real(unit, default, description, *, low=None, high=None, low_open=False, high_open=False,
         optional=False, physical=None, added_later=False):
    """A number (TOML float or integer, stored as float)."""
    return _declare("float", unit, default, description, low=low, high=high, low_open=low_open,
                    high_open=high_open, optional=optional, physical=physical,
                    added_later=added_later)


def integer(unit, default, description, *, low=None, high=None, optional=False,
            added_later=False):
    return _declare("int", unit, default, description, low=low, high=high, optional=optional,
                    added_later=added_later)


def vec3(unit, default, description, *, physical=None, optional=False, added_later=False):
    """Three numbers [x, y, z] (each checked against the range)."""
    return _declare("vec3", unit, default, description, physical=physical, optional=optional,
                    added_later=added_later)


def string(default, description, *, optional=False):
    """A non-empty string."""
    return _declare("str", "-", default, description, optional=optional)


def choice(default, description, choices, *, optional=False, added_later=False):
    return _declare("choice", "-", default, description, choices=tuple(choices),
                    optional=optional, added_later=added_later)


def flag(default, description):
    return _declare("bool", "-", default, description)


def filepath(default, description, *, optional=False, folder=False):
    """A file (``folder``: or a folder) relative to the scene file, or ``"default"`` when that
    is the default."""
    return _declare("path", "-", default, description, optional=optional, folder=folder)


def effect_list(description):
    return _declare("effects", "-", REQUIRED, description)


def _spec_of(section_name: str, name: str, decl: dict) -> FieldSpec:
    decl = dict(decl)
    physical = decl.pop("physical", None)
    spec = FieldSpec(section_name, name, **decl, physical=physical)
    if physical is None:
        return spec
    # the physical range tightens the field's own bound, never loosens it; the field's
    # openness at its own low bound is kept, the physical bounds are closed
    low, high = physical
    if spec.low is not None and spec.low > low:
        low = spec.low
    low_open = spec.low_open and low == spec.low
    return dataclasses.replace(spec, low=low, high=high, low_open=low_open, high_open=False)


def section(name: str, *, listed: tuple[str, ...] | None = None):
    """Class decorator: a frozen keyword-only dataclass whose declared fields are the keys of
    the scene section ``name``; sets ``SECTION`` and ``FIELDS`` (FieldSpecs, in the order of
    the class body, or of ``listed`` where a field's dataclass position is kept apart from its
    place in the reference: dataclass field order is part of the scene's fingerprint,
    :func:`dem_core.io.checkpoint.fingerprint`). Fields without a declaration (a nested section)
    are not keys."""
    def wrap(cls):
        own_post_init = cls.__dict__.get("__post_init__")

        def __post_init__(self):
            # a section built in Python (the API, dataclasses.replace) keeps its numbers in
            # the same ranges as a scene file's: young_modulus = 1e300 (a DEM step of 1e-151 s)
            # is refused here too, naming the field (issue 33)
            for spec in type(self).FIELDS:
                if spec.kind in ("float", "int", "vec3"):
                    value = getattr(self, spec.name)
                    if value is None and spec.optional:
                        continue
                    if spec.kind == "vec3":
                        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") \
                                or len(value) != 3:
                            raise fail(spec, f"got {type_name(value)} {value!r}")
                        for v in value:
                            _check_number(spec, v)
                    else:
                        _check_number(spec, value)
            if own_post_init is not None:
                own_post_init(self)

        cls.__post_init__ = __post_init__
        cls = dataclass(frozen=True, kw_only=True)(cls)
        specs = {f.name: _spec_of(name, f.name, f.metadata["scene_field"])
                 for f in dataclasses.fields(cls) if "scene_field" in f.metadata}
        order = listed if listed is not None else tuple(specs)
        if sorted(order) != sorted(specs):
            raise AssertionError(f"[{name}]: listed {order} are not the declared fields")
        cls.SECTION = name
        cls.FIELDS = tuple(specs[n] for n in order)
        return cls
    return wrap


# -- validation -------------------------------------------------------------------------------
def type_name(value) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array",
            dict: "table"}.get(type(value), type(value).__name__)


def fail(spec: FieldSpec, problem: str) -> SceneError:
    """The one message of a bad value: field path, problem, expected type, range, unit."""
    unit = "" if spec.unit == "-" else f" {spec.unit}"
    what = {"float": "a number", "int": "an integer", "vec3": "an array of 3 numbers",
            "bool": "a boolean", "str": "a string", "choice": "a string", "path": "a string",
            "effects": "an array of strings"}[spec.kind]
    detail = f"{problem}; expected {what} in {spec.range_text()}{unit}"
    return SceneError(f"{spec.path}: {detail} ({spec.description})", path=spec.path,
                      detail=detail, description=spec.description)


def _check_number(spec: FieldSpec, value) -> float:
    import numbers
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise fail(spec, f"got {type_name(value)} {value!r}")
    try:
        value = float(value)
    except OverflowError:     # an integer beyond any float, 10**400
        digits = int(int(value).bit_length() * 0.30103) + 1
        raise fail(spec, f"an integer of about {digits} digits is out of range") from None
    if not math.isfinite(value):
        raise fail(spec, f"got non-finite value {value}")
    lo, hi = spec.low, spec.high
    if (lo is not None and (value < lo or (spec.low_open and value == lo))) or \
       (hi is not None and (value > hi or (spec.high_open and value == hi))):
        raise fail(spec, f"{fmt(value)} is out of range")
    return value


def convert(spec: FieldSpec, value, base_dir: Path | None):
    """The checked value of ``spec`` (SceneError otherwise)."""
    kind = spec.kind
    if kind == "float":
        return _check_number(spec, value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail(spec, f"got {type_name(value)} {value!r}")
        _check_number(spec, value)
        return int(value)
    if kind == "bool":
        if not isinstance(value, bool):
            raise fail(spec, f"got {type_name(value)} {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str) or not value.strip():
            raise fail(spec, f"got {type_name(value)} {value!r}")
        return value
    if kind == "choice":
        if not isinstance(value, str) or value not in spec.choices:
            raise fail(spec, f"got {type_name(value)} {value!r}")
        return value
    if kind == "vec3":
        if not isinstance(value, list) or len(value) != 3:
            raise fail(spec, f"got {type_name(value)} {value!r}")
        return tuple(_check_number(spec, v) for v in value)
    if kind == "effects":
        from dem_core.engine.effects import EFFECTS
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise fail(spec, f"got {type_name(value)} {value!r}")
        for v in value:
            if v not in EFFECTS:
                raise fail(spec, f"unknown effect {v!r}")
        if len(set(value)) != len(value):
            dup = sorted({v for v in value if value.count(v) > 1})
            raise fail(spec, f"effect listed twice: {', '.join(dup)}")
        return tuple(value)
    if kind == "path":
        if not isinstance(value, str) or not value.strip():
            raise fail(spec, f"got {type_name(value)} {value!r}")
        if value == "default" and spec.default == "default":
            return value
        from dem_core.engine.errors import expand_user
        try:
            path = expand_user(value)
        except ValueError as exc:
            raise fail(spec, str(exc)) from None
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        from dem_core.engine.errors import not_a_file
        try:
            found = path.exists()
        except OSError:               # a name too long for the file system, ...
            raise fail(spec, f"{value!r}: {not_a_file(path)}") from None
        if not found:
            raise fail(spec, f"{value!r} does not exist (looked for {path})")
        if not path.is_file() and not (path.is_dir() and spec.folder):
            # a folder, a FIFO (reading it blocks for ever), a device: named, not read
            raise fail(spec, f"{value!r} is {not_a_file(path)} (looked for {path})")
        return path.resolve()
    raise AssertionError(kind)  # pragma: no cover


def section_values(specs: dict, section_name: str, table: dict, base_dir: Path | None) -> dict:
    """{key: checked value} of one section's TOML table (defaults filled in); ``specs``: the
    section's FieldSpecs by name. SceneError names an unknown key or the first bad value."""
    for key in table:
        if key not in specs:
            known = ", ".join(specs)
            raise SceneError(f"{section_name}.{key}: unknown key; [{section_name}] accepts: "
                             f"{known}")
    values = {}
    for name, spec in specs.items():
        if name in table:
            values[name] = convert(spec, table[name], base_dir)
        elif spec.required:
            raise fail(spec, "missing")
        else:
            values[name] = spec.default
    return values
