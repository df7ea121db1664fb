"""One declaration per scene field (issue 17 §2): a field declared once gives the dataclass,
its validation and its reference row; the physical range tightens the field's own bound."""
from __future__ import annotations

import dataclasses

import pytest

from dem_core.config import scene
from dem_core.config.scene_fields import (POS, REQUIRED, SceneError, choice, integer, real, section,
                                          section_values)
from tests.support.shipped import PUNCH_SMALL_SCENE


@section("toy")
class Toy:
    speed: float = real("m/s", REQUIRED, "toy speed", **POS, physical=(1e-3, 10.0))
    count: int = integer("-", 3, "toy count", low=1, high=9)
    mode: str = choice("a", "toy mode", ("a", "b"))


def test_a_declaration_is_dataclass_validation_and_reference():
    assert [f.name for f in dataclasses.fields(Toy)] == ["speed", "count", "mode"]
    specs = {s.name: s for s in Toy.FIELDS}
    assert specs["speed"].path == "toy.speed" and specs["speed"].physical == (1e-3, 10.0)
    # the physical range replaces the open bound at 0 by its closed 1e-3, and adds the top
    assert specs["speed"].range_text() == "[0.001, 10]"
    assert Toy(**section_values(specs, "toy", {"speed": 2}, None)) == Toy(speed=2.0)
    with pytest.raises(SceneError, match=r"toy\.speed: 11 is out of range; expected a number "
                                         r"in \[0.001, 10\] m/s \(toy speed\)"):
        section_values(specs, "toy", {"speed": 11.0}, None)
    with pytest.raises(SceneError, match=r"toy\.speed: missing"):
        section_values(specs, "toy", {}, None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        Toy(speed=1.0).speed = 2.0


def test_scene_fields_come_from_the_section_declarations():
    assert scene.SCENE_FIELDS == tuple(s for cls in scene.SECTION_CLASSES for s in cls.FIELDS)
    assert {s.path for s in scene.SCENE_FIELDS if s.physical} == set(scene.PHYSICAL_RANGES)
    # every declared key is a dataclass field of its section, and nothing else is
    for cls in scene.SECTION_CLASSES:
        names = {f.name for f in dataclasses.fields(cls)} - {"propeller"}
        assert names == {s.name for s in cls.FIELDS}, cls.__name__
    # the reference lists ridge.sleep_speed and contact_reuse after frac; the dataclass keeps
    # them after the fields of the start, in the order they came (fingerprints of existing
    # checkpoints), and freeze_bond_strength after them
    ridge = [s.name for s in scene.RidgeParams.FIELDS]
    assert ridge.index("sleep_speed") == ridge.index("frac") + 1
    assert ridge.index("contact_reuse") == ridge.index("frac") + 2
    assert [f.name for f in dataclasses.fields(scene.RidgeParams)[-3:]] == [
        "sleep_speed", "contact_reuse", "freeze_bond_strength"]


def test_a_key_added_later_enters_fingerprints_only_off_its_default():
    from dem_core.io.checkpoint import _canonical, fingerprint
    s = scene.load_scene(PUNCH_SMALL_SCENE)
    assert s.ridge.contact_reuse == 0.0
    assert "contact_reuse" not in repr(_canonical(s))      # checkpoints of before stay valid
    assert "sleep_speed" in repr(_canonical(s))            # a key from the start always enters
    on = dataclasses.replace(s, ridge=dataclasses.replace(s.ridge, contact_reuse=0.05))
    assert "contact_reuse" in repr(_canonical(on))
    assert fingerprint(on) != fingerprint(s)
