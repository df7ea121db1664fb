"""Ridge files: exact round trip, and damaged / foreign / wrong-version files refused clearly."""
from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from dem_core.io import ridgefile
from dem_core.io.ridgefile import (FORMAT_VERSION, REQUIRED_ARRAYS, RidgeFileError, load_ridge,
                                   save_ridge)


def _bodies(n=6, seed=3):
    """n convex bodies (boxes and icospheres from trimesh) with a random state."""
    rng = np.random.default_rng(seed)
    meshes = []
    for i in range(n):
        if i % 2:
            mesh = trimesh.creation.box(extents=rng.uniform(0.02, 0.1, 3))
        else:
            mesh = trimesh.creation.icosphere(subdivisions=1, radius=rng.uniform(0.02, 0.05))
        mesh.apply_translation(-mesh.center_mass)
        meshes.append(mesh)
    nv = np.cumsum([0] + [len(m.vertices) for m in meshes])
    nt = np.cumsum([0] + [len(m.faces) for m in meshes])
    density = np.full(n, 900.0)
    mass = np.array([m.volume for m in meshes]) * density
    inertia = np.array([np.linalg.eigvalsh(m.moment_inertia) for m in meshes]) * density[:, None]
    arrays = {
        "position": rng.normal(size=(n, 3)),
        "quaternion": Rotation.random(n, random_state=seed).as_quat()[:, [3, 0, 1, 2]],
        "velocity": rng.normal(size=(n, 3)),
        "angular_velocity": rng.normal(size=(n, 3)),
        "mass": mass,
        "inertia": inertia,
        "vert_offset": nv.astype(np.int64),
        "vertices": np.concatenate([m.vertices for m in meshes]),
        "tri_offset": nt.astype(np.int64),
        "triangles": np.concatenate([m.faces + nv[i] for i, m in enumerate(meshes)]),
        "density": density,
        "young_modulus": np.full(n, 90900.0),
        "n_edges": rng.integers(4, 9, n),
    }
    arrays["quaternion"] /= np.linalg.norm(arrays["quaternion"], axis=1, keepdims=True)
    return arrays, meshes


META = {"scene": "punch_small", "seed": 7,
        "creation": {"keel_depth": 0.2473, "porosity": 0.5512, "time": 12.5, "pieces": 6}}


@pytest.fixture()
def saved(tmp_path):
    arrays, meshes = _bodies()
    path = save_ridge(tmp_path / "ridge.npz", arrays, META)
    return path, arrays, meshes


def test_round_trip_is_bitwise_exact(saved):
    path, arrays, meshes = saved
    data = load_ridge(path)
    assert set(data.arrays) == set(arrays)
    for name, arr in arrays.items():
        got = data.arrays[name]
        assert got.shape == arr.shape
        assert got.tobytes() == np.ascontiguousarray(arr).astype(got.dtype).tobytes(), name
    assert data.n_bodies == 6 and data.format_version == FORMAT_VERSION
    for key, value in META.items():
        assert data.metadata[key] == value
    assert "code_version" in data.metadata
    # body geometry read back equals the trimesh meshes that were written
    for i, mesh in enumerate(meshes):
        back = trimesh.Trimesh(data.body_vertices(i), data.body_triangles(i), process=False)
        assert back.volume == pytest.approx(mesh.volume, rel=1e-14)
    assert data.position is data.arrays["position"]
    with pytest.raises(ValueError):
        data.position[0, 0] = 1.0  # read-only


def test_file_is_plain_npz_without_pickles(saved):
    path, _, _ = saved
    with np.load(path, allow_pickle=False) as npz:
        assert str(npz["format"]) == ridgefile.FORMAT_NAME
        assert int(npz["format_version"]) == FORMAT_VERSION
        assert json.loads(str(npz["metadata"]))["scene"] == "punch_small"
        assert len(str(npz["checksum"])) == 64


def test_missing_file(tmp_path):
    with pytest.raises(RidgeFileError, match="no such file"):
        load_ridge(tmp_path / "none.npz")


def test_truncated_file_is_refused(saved):
    path, _, _ = saved
    raw = path.read_bytes()
    for keep in (len(raw) // 2, len(raw) - 10, 100):
        path.write_bytes(raw[:keep])
        with pytest.raises(RidgeFileError, match="unreadable or corrupted"):
            load_ridge(path)


def test_flipped_byte_in_any_array_is_refused(saved):
    path, _, _ = saved
    raw = path.read_bytes()
    with zipfile.ZipFile(path) as zf:
        infos = zf.infolist()
    for info in infos:
        # local header: 30 bytes + name + extra field, then the member's compressed data
        name_len = int.from_bytes(raw[info.header_offset + 26:info.header_offset + 28], "little")
        extra_len = int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
        start = info.header_offset + 30 + name_len + extra_len
        damaged = bytearray(raw)
        damaged[start + info.compress_size // 2] ^= 0x5A
        path.write_bytes(bytes(damaged))
        with pytest.raises(RidgeFileError) as err:
            load_ridge(path)
        assert str(path) in str(err.value)


def _rewrite(path, change):
    """Rewrite the archive with `change(entries)` applied, keeping the old checksum."""
    with np.load(path, allow_pickle=False) as npz:
        entries = {k: npz[k] for k in npz.files}
    change(entries)
    with open(path, "wb") as fh:
        np.savez(fh, **entries)


@pytest.mark.parametrize("change,message", [
    (lambda e: e.pop("mass"), "missing array(s) mass"),
    (lambda e: e.update(position=e["position"][:, :2].copy()), "'position' has shape (6, 2)"),
    (lambda e: e.update(position=e["position"].astype(np.float32)),
     "'position' has dtype float32, expected float64"),
    (lambda e: e.update(triangles=e["triangles"][:-1]), "'tri_offset' must rise"),
    (lambda e: e.update(velocity=e["velocity"] + 1e-12), "checksum mismatch"),
    (lambda e: e.update(format_version=np.array(FORMAT_VERSION + 1)),
     f"format_version {FORMAT_VERSION + 1} found, expected {FORMAT_VERSION}"),
    (lambda e: e.update(format=np.array("something else")), "format is 'something else'"),
    (lambda e: e.pop("format"), "not a ridge file"),
    (lambda e: e.update(colour=np.zeros(6)), "unknown array(s) colour"),
    (lambda e: e.update(metadata=np.array("{not json")), "checksum mismatch"),
])
def test_damaged_content_is_refused_with_the_reason(saved, change, message):
    path, _, _ = saved
    _rewrite(path, change)
    with pytest.raises(RidgeFileError) as err:
        load_ridge(path)
    assert message in str(err.value)
    assert isinstance(err.value, ValueError)


def test_object_arrays_are_refused_without_unpickling(saved):
    path, _, _ = saved
    with np.load(path, allow_pickle=False) as npz:
        entries = {k: npz[k] for k in npz.files}
    entries["metadata"] = np.array([{"scene": "x"}], dtype=object)
    with open(path, "wb") as fh:
        np.savez(fh, **entries)
    with pytest.raises(RidgeFileError, match="unreadable or corrupted"):
        load_ridge(path)


@pytest.mark.parametrize("change,message", [
    (lambda a: a.update(quaternion=a["quaternion"] * 1.01), "unit quaternions"),
    (lambda a: a.update(mass=-a["mass"]), "'mass' must be > 0"),
    (lambda a: a["position"].__setitem__((0, 0), np.nan), "non-finite"),
    (lambda a: a["triangles"].__setitem__((0, 0), a["vert_offset"][1] + 1), "triangle 0 of body 0"),
    (lambda a: a.pop("young_modulus"), "missing array(s) young_modulus"),
    (lambda a: a.update(vert_offset=a["vert_offset"].astype(np.float64)), "losslessly"),
])
def test_save_refuses_bad_arrays_and_writes_nothing(tmp_path, change, message):
    arrays, _ = _bodies()
    change(arrays)
    target = tmp_path / "ridge.npz"
    with pytest.raises(RidgeFileError, match=message.replace("(", r"\(").replace(")", r"\)")):
        save_ridge(target, arrays, META)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("meta,message", [({"seed": 1}, "scene"), ({"scene": "a"}, "seed"),
                                          ({"scene": "a", "seed": 1, "x": np.nan}, "JSON")])
def test_save_refuses_bad_metadata(tmp_path, meta, message):
    arrays, _ = _bodies()
    with pytest.raises(RidgeFileError, match=message):
        save_ridge(tmp_path / "r.npz", arrays, meta)


def test_failed_write_keeps_the_previous_file(saved, monkeypatch):
    path, arrays, _ = saved
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")
    monkeypatch.setattr(ridgefile.np, "savez_compressed", broken)
    with pytest.raises(OSError, match="disk full"):
        save_ridge(path, arrays, {**META, "seed": 8})
    assert path.read_bytes() == before
    assert [p.name for p in path.parent.iterdir()] == [path.name]


def test_any_suffix_is_kept(tmp_path):
    arrays, _ = _bodies(2)
    path = save_ridge(tmp_path / "ridge.dat", arrays, META)
    assert path.is_file() and not (tmp_path / "ridge.dat.npz").exists()
    assert load_ridge(path).n_bodies == 2


def test_required_array_list_is_complete():
    assert {"position", "quaternion", "velocity", "angular_velocity", "mass", "inertia",
            "vert_offset", "vertices", "tri_offset", "triangles"} <= set(REQUIRED_ARRAYS)


def _bonded(arrays):
    """Two freeze bonds (dem_core.engine.bonds) between bodies 0-1 and 2-3."""
    arrays.update(bond_body=np.array([[0, 1], [2, 3]], dtype=np.int64),
                  bond_point=np.zeros((2, 2, 3)), bond_area=np.array([1e-4, 2e-4]),
                  bond_rotation=np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)))
    return arrays


def test_bonds_round_trip(tmp_path):
    arrays = _bonded(_bodies()[0])
    loaded = load_ridge(save_ridge(tmp_path / "ridge.npz", arrays, META))
    for name in ("bond_body", "bond_point", "bond_area", "bond_rotation"):
        assert np.array_equal(loaded.arrays[name], arrays[name]), name


@pytest.mark.parametrize("change,message", [
    (lambda a: a["bond_body"].__setitem__((1, 1), 6), "'bond_body' must index the 6 bodies"),
    (lambda a: a["bond_body"].__setitem__((1, 1), 2), "two different bodies"),
    (lambda a: a["bond_area"].__setitem__(0, 0.0), "'bond_area' must be > 0"),
    (lambda a: a["bond_rotation"].__setitem__((0, 0), 0.5), "'bond_rotation' must hold unit"),
    (lambda a: a["bond_point"].__setitem__((0, 0, 0), np.inf), "non-finite"),
    (lambda a: a.pop("bond_rotation"), "need all of bond_body, bond_point, bond_area, "
                                       "bond_rotation; found only"),
    (lambda a: a.update(bond_area=np.ones(3)),
     "'bond_body' has shape (2, 2), expected (K, 2) = (3, 2)"),
])
def test_bad_bonds_are_refused_and_nothing_is_written(tmp_path, change, message):
    arrays = _bonded(_bodies()[0])
    change(arrays)
    with pytest.raises(RidgeFileError, match=message.replace("(", r"\(").replace(")", r"\)")):
        save_ridge(tmp_path / "ridge.npz", arrays, META)
    assert list(tmp_path.iterdir()) == []
