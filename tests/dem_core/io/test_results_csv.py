"""The one result type and its CSV file (dem_core.io.results): the text written checked against
Python's own %-formatting, values and header comment read back, and the refusals (missing
column, empty file, no file) naming the file."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dem_core.io.results import RunResult, read_result_csv, write_result_csv

#: values whose 10-digit text is not their shortest repr, plus signed zero, a large and a tiny one
VALUES = [1.0 / 3.0, math.pi * 1e-7, -2.5e10, 0.0, -0.0, 123456789012.0, 2.0 ** -60, 0.1 + 0.2]


def _result():
    t = np.arange(len(VALUES), dtype=float) * 0.25
    return RunResult({"time": t, "force": np.array(VALUES)}, {"steps": 8},
                     "ridge punch test: force in N\nkeel depth 0.35 m")


def test_ten_digit_text_and_values_as_python_formats_them(tmp_path):
    result = _result()
    path = write_result_csv(tmp_path / "r.csv", result)
    expected = ["# ridge punch test: force in N", "# keel depth 0.35 m", "time,force"]
    expected += ["%.10g,%.10g" % (t, v) for t, v in zip(result["time"], VALUES)]
    assert path.read_bytes() == ("\n".join(expected) + "\n").encode()
    back = read_result_csv(path, ("time", "force"))
    assert list(back) == ["time", "force"] and len(back) == 2
    want = [float("%.10g" % v) for v in VALUES]
    assert back["force"].tolist() == want
    # 10 digits round 1/3 and 0.1 + 0.2: the file is not the full-precision one
    assert back["force"][0] != VALUES[0] and back["force"][7] == 0.3
    assert math.copysign(1.0, back["force"][4]) == -1.0          # -0 stays negative
    assert back.comment == result.comment
    assert back.info == {}                                         # run figures stay out of files


def test_full_precision_reads_back_every_bit(tmp_path):
    path = write_result_csv(tmp_path / "r.csv", _result().with_comment(None), digits=None)
    lines = path.read_text().splitlines()
    assert lines[0] == "time,force" and lines[1:] == [
        f"{repr(t)},{repr(v)}" for t, v in zip(_result()["time"].tolist(), VALUES)]
    assert read_result_csv(path)["force"].tolist() == VALUES


def test_columns_chosen_and_ordered(tmp_path):
    result = _result()
    path = write_result_csv(tmp_path / "r.csv", result, ["force", "time"])
    assert path.read_text().splitlines()[2] == "force,time"
    with pytest.raises(ValueError, match=r"no column\(s\) drag, lift") as err:
        write_result_csv(tmp_path / "bad.csv", result, ["time", "drag", "lift"])
    assert "bad.csv" in str(err.value)
    short = RunResult({"time": np.zeros(3), "force": np.zeros(2)})
    with pytest.raises(ValueError, match="differ in length: time 3, force 2"):
        write_result_csv(tmp_path / "bad.csv", short)
    # refused before anything is written: no file, no temporary beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv"]


def test_empty_columns_write_the_header_only(tmp_path):
    path = write_result_csv(tmp_path / "r.csv", RunResult({"time": [], "x": []}))
    assert path.read_text() == "time,x\n"
    back = read_result_csv(path, ("time",))
    assert list(back) == ["time", "x"] and back["x"].shape == (0,)


def test_missing_columns_named_with_the_file(tmp_path):
    path = write_result_csv(tmp_path / "run.csv", _result())
    with pytest.raises(ValueError) as err:
        read_result_csv(path, ("time", "depth", "force_net"), what="punch CSV")
    assert str(err.value) == f"punch CSV {str(path)!r}: missing column(s) depth, force_net"


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n# and another\n"])
def test_empty_file_refused(tmp_path, text):
    path = tmp_path / "empty.csv"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        read_result_csv(path, what="ship CSV")
    assert str(err.value) == f"ship CSV {str(path)!r}: empty file (no header line)"


def test_missing_file_and_folder_refused(tmp_path):
    with pytest.raises(ValueError) as err:
        read_result_csv(tmp_path / "nowhere.csv", what="punch CSV")
    assert str(err.value) == f"punch CSV {str(tmp_path / 'nowhere.csv')!r}: no such file"
    with pytest.raises(ValueError, match="punch CSV .*: a folder"):
        read_result_csv(tmp_path, what="punch CSV")


def test_bad_rows_refused_with_their_line(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("# c\ntime,x\n0,1\n1,2,3\n")
    with pytest.raises(ValueError, match=r"bad.csv' line 4: 3 values for the 2 columns"):
        read_result_csv(path)
    path.write_text("time,x\n0,one\n")
    with pytest.raises(ValueError, match=r"line 2: not numbers: '0,one'"):
        read_result_csv(path)
    path.write_text("time,x,time\n0,1,2\n")
    with pytest.raises(ValueError, match=r"column\(s\) named twice: time"):
        read_result_csv(path)


def test_punch_and_ship_files_keep_their_columns(tmp_path):
    """write_punch_csv writes exactly the punch CSV columns (drag stays in the result);
    write_ship_csv the ship CSV's, then the loads in the order they came."""
    from dem_core.punch import CSV_COLUMNS as PUNCH, read_punch_csv, write_punch_csv
    punch = RunResult({name: np.full(2, 1.5) for name in ("drag",) + PUNCH[::-1]})
    path = write_punch_csv(tmp_path / "p.csv", punch.with_comment("punch"))
    assert path.read_text().splitlines()[:2] == ["# punch", ",".join(PUNCH)]
    assert list(read_punch_csv(path)) == list(PUNCH)
    ship_run = pytest.importorskip("ridge_cosim.ship_run")
    columns = {"ridge_fx_bow": np.ones(2), "covered_area_bow": np.ones(2)}
    columns.update({name: np.zeros(2) for name in ship_run.CSV_COLUMNS})
    path = ship_run.write_ship_csv(tmp_path / "s.csv", RunResult(columns))
    assert list(ship_run.read_ship_csv(path)) == list(ship_run.CSV_COLUMNS) + [
        "ridge_fx_bow", "covered_area_bow"]
    with pytest.raises(ValueError, match=r"punch CSV .*s.csv': missing column\(s\) depth, "
                                         r"force_net"):
        read_punch_csv(path)
    with pytest.raises(ValueError, match=r"ship CSV .*p.csv': missing column\(s\) x, vx"):
        ship_run.read_ship_csv(tmp_path / "p.csv")
