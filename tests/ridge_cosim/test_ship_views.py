"""A ship run you can look at (issue 31 part 2): `ridge ship --vtk/--views/--animation` on the
small ship scene for a few hundredths of a second, monolithic and co-simulated (the views read
the ridge FMU's serialized state), and the refusals of bad options."""
from __future__ import annotations

import base64
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from ridge_cosim.ship_run import read_ship_csv
from ridge_cli import main as cli
from tests.support.shipped import SHIP_SMALL_SCENE

SCENE = SHIP_SMALL_SCENE
N_PIECES = 163   # the shipped ship_small ridge
T_END = 0.05     # s


def _series(folder: Path):
    """(pvd entries [(time, file, part)], {file: parsed root}) of the one .pvd in folder."""
    pvds = list(folder.glob("*.pvd"))
    assert len(pvds) == 1
    entries = [(float(d.get("timestep")), d.get("file"), int(d.get("part")))
               for d in ET.parse(pvds[0]).getroot().iter("DataSet")]
    roots = {file: ET.parse(folder / file).getroot() for _, file, _ in entries}
    return entries, roots


def _array(root, name) -> np.ndarray:
    """A DataArray in VTK's inline binary encoding: base64 of a UInt64 byte count and the
    little-endian values (ridge_cosim.ship_views writes nothing else)."""
    for da in root.iter("DataArray"):
        if da.get("Name") == name:
            assert da.get("format") == "binary", (name, da.get("format"))
            raw = base64.b64decode(da.text)
            nbytes = int(np.frombuffer(raw[:8], dtype="<u8")[0])
            assert nbytes == len(raw) - 8
            return np.frombuffer(raw[8:], dtype={"Float64": "<f8", "Int64": "<i8"}[
                da.get("type")]).astype(float)
    raise KeyError(name)


def _points(root) -> np.ndarray:
    return _array(root, "Points").reshape(-1, 3)


def _check_series(folder: Path, columns: dict, expected_frames: int) -> None:
    entries, roots = _series(folder)
    parts = {part for _, _, part in entries}
    assert parts == {0, 1}                        # rubble, hull
    rubble = [(t, roots[f]) for t, f, p in entries if p == 0]
    hull = [(t, roots[f]) for t, f, p in entries if p == 1]
    assert len(rubble) == len(hull) == expected_frames
    for _, root in rubble:
        piece = root.find("PolyData/Piece")
        points = _points(root)
        assert points.shape[0] == int(piece.get("NumberOfPoints"))
        assert np.all(np.isfinite(points))
        assert np.unique(_array(root, "body_id")).size == N_PIECES
        assert _array(root, "connectivity").size == 3 * int(piece.get("NumberOfPolys"))
    # the hull moves with the ship: every frame's points shifted by the CSV's x
    t0, h0 = hull[0]
    assert t0 == 0.0
    assert columns["time"][-1] == pytest.approx(hull[-1][0], abs=1e-9)
    for t, root in hull[1:]:
        row = int(np.argmin(np.abs(columns["time"] - t)))
        assert columns["time"][row] == pytest.approx(t, abs=1e-9)
        shift = _points(root) - _points(h0)
        assert shift[:, 0] == pytest.approx(columns["x"][row] - columns["x"][0], abs=2e-9)
        assert shift[:, 1] == pytest.approx(0.0, abs=1e-9)
    assert hull[-1][0] > 0 and np.ptp(_points(hull[-1][1])[:, 0]) > 5.0   # the whole hull


def _gif_frames(path: Path) -> int:
    from PIL import Image
    with Image.open(path) as image:
        return image.n_frames


def _check_views(folder: Path, columns: dict, asked: list[str]) -> None:
    index = json.loads((folder / "views.json").read_text())
    names = [v["file"] for v in index["views"]]
    assert names == asked + ["min_speed.png", "end.png"]
    for name in names:
        from PIL import Image
        with Image.open(folder / name) as image:
            assert image.format == "PNG" and image.size[0] > 1000
    moments = {v["file"]: v for v in index["views"]}
    k = int(np.argmin(columns["vx"]))
    assert moments["min_speed.png"]["time"] == pytest.approx(columns["time"][k], abs=1e-9)
    assert moments["min_speed.png"]["vx"] == pytest.approx(columns["vx"][k], abs=1e-9)
    assert moments["end.png"]["time"] == pytest.approx(columns["time"][-1], abs=1e-9)


@pytest.fixture(scope="module")
def monolithic_run(tmp_path_factory):
    """The monolithic run with all three options: (its folder, the --vtk-every used)."""
    every = 100      # DEM steps
    out = tmp_path_factory.mktemp("mono") / "run"
    assert cli.main(["ship", str(SCENE), "--max-time", str(T_END), "-q", "-o",
                     str(out / "ship.csv"), "--vtk", str(out / "vtk"), "--vtk-every", str(every),
                     "--views", str(out / "views"), "--view-times", "0.02", "--animation",
                     str(out / "bottom.gif")]) == 0
    return out, every


def test_monolithic_run_writes_series_views_and_animation_and_the_csv_is_unchanged(
        monolithic_run, tmp_path):
    out, every = monolithic_run
    args = ["ship", str(SCENE), "--max-time", str(T_END), "-q"]
    columns = read_ship_csv(out / "ship.csv")
    steps = int(columns["dem_steps"][-1])
    frames = 1 + steps // every + (steps % every != 0)   # step 0, every N, the last step
    assert frames >= 3
    _check_series(out / "vtk", columns, frames)
    _check_views(out / "views", columns, ["t_0.020.png"])
    assert _gif_frames(out / "bottom.gif") == frames
    # looking changes nothing: the CSV of the run without the options, byte for byte
    assert cli.main(args + ["-o", str(tmp_path / "plain.csv")]) == 0
    assert (tmp_path / "plain.csv").read_bytes() == (out / "ship.csv").read_bytes()


def test_vtk_frames_load_in_vtk_s_own_reader(monolithic_run):
    """The binary frames read by VTK's XML reader (ParaView's) give the pieces and the hull of
    the frame as decoded here; the series is binary, not printed numbers."""
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy
    out = monolithic_run[0] / "vtk"
    entries, roots = _series(out)
    assert {da.get("format") for r in roots.values() for da in r.iter("DataArray")} == {"binary"}
    for _, file, part in (entries[0], entries[1], entries[-2], entries[-1]):
        reader = vtk.vtkXMLPolyDataReader()
        reader.SetFileName(str(out / file))
        reader.Update()
        poly = reader.GetOutput()
        points = vtk_to_numpy(poly.GetPoints().GetData())
        assert np.array_equal(points, _points(roots[file]))     # float64, exact
        assert poly.GetNumberOfPolys() == int(roots[file].find("PolyData/Piece")
                                              .get("NumberOfPolys"))
        if part == 0:
            cells = poly.GetCellData()
            assert np.array_equal(vtk_to_numpy(cells.GetArray("body_id")),
                                  _array(roots[file].find("PolyData/Piece/CellData"), "body_id"))
            speed = vtk_to_numpy(poly.GetPointData().GetArray("velocity_magnitude"))
            velocity = vtk_to_numpy(poly.GetPointData().GetArray("velocity"))
            assert np.allclose(speed, np.linalg.norm(velocity, axis=1), rtol=1e-14, atol=0)
            assert np.unique(vtk_to_numpy(cells.GetArray("body_id"))).size == N_PIECES


def test_cosim_run_reads_the_ridge_fmu_state(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["ship", str(SCENE), "--mode", "cosim", "--step", "0.01", "--max-time",
                     str(T_END), "-q", "-o", str(out / "ship.csv"), "--vtk", str(out / "vtk"),
                     "--vtk-every", "2", "--views", str(out / "views"), "--view-color",
                     "speed", "--animation", str(out / "bottom.gif")]) == 0
    columns = read_ship_csv(out / "ship.csv")
    assert len(columns["time"]) == 6                      # 5 communication steps
    _check_series(out / "vtk", columns, 4)                # steps 0, 2, 4 and the last, 5
    _check_views(out / "views", columns, [])
    assert _gif_frames(out / "bottom.gif") == 4
    # the rubble moved in the FMU between the first and the last frame
    entries, roots = _series(out / "vtk")
    rubble = [roots[f] for _, f, p in entries if p == 0]
    assert np.abs(_points(rubble[-1]) - _points(rubble[0])).max() > 1e-4


@pytest.mark.parametrize("extra, message", [
    (["--vtk-every", "5"], "--vtk-every: needs --vtk DIR or --animation OUT"),
    (["--vtk", "V", "--vtk-every", "0"], "--vtk-every: must be an integer >= 1"),
    (["--view-times", "1"], "--view-times: needs --views DIR"),
    (["--views", "V", "--view-times", "1,x"], "--view-times: '1,x' is not a comma-separated"),
    (["--views", "V", "--view-times", "9"], "--view-times: 9 s is after the run's end"),
    (["--view-color", "speed"], "--view-color: needs --views DIR or --animation OUT"),
    (["--animation", "A.avi"], "--animation: expected a file ending in .gif or .mp4"),
    (["--animation", "A.gif", "--animation-fps", "0"], "--animation-fps: must be in (0, 100]"),
    (["--mode", "osp", "--views", "V"], "--views: not with --mode osp"),
    (["--vtk", "FILE"], "--vtk: 'FILE' is a file, not a folder"),
])
def test_bad_view_options_are_refused_in_one_line_and_nothing_is_written(tmp_path, capsys, extra,
                                                                          message):
    (tmp_path / "FILE").write_text("x")
    extra = [str(tmp_path / a) if a in ("V", "A.avi", "A.gif", "FILE") else a for a in extra]
    message = message.replace("'FILE'", repr(str(tmp_path / "FILE")))
    assert cli.main(["ship", str(SCENE), "--max-time", "0.1", "-q", "-o",
                     str(tmp_path / "ship.csv")] + extra) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["FILE"]
