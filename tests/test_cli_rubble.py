"""`ridge rubble` and `ridge demo` through ridge_cli.main.main."""
import numpy as np
import pytest

from ridge_cli.main import main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("shape", ["polygon", "box"])
def test_rubble_writes_the_figure(tmp_path, shape, capsys):
    figure = tmp_path / "sub" / "hist.png"
    assert main(["rubble", "--n", "300", "--thickness", "0.03", "--seed", "4",
                 "--shape", shape, "-o", str(figure)]) == 0
    assert figure.read_bytes()[:8] == PNG_MAGIC
    assert sorted(p.name for p in figure.parent.iterdir()) == ["hist.png"]  # no temp file left
    assert str(figure) in capsys.readouterr().out


def test_demo_runs_monolithic_and_cosimulated_and_compares(tmp_path, capsys):
    outdir = tmp_path / "demo"
    assert main(["demo", "-o", str(outdir), "--max-time", "0.05", "-q"]) == 0
    assert sorted(p.name for p in outdir.iterdir()) == ["ship_cosim.csv", "ship_demo.png",
                                                        "ship_monolithic.csv"]
    assert (outdir / "ship_demo.png").read_bytes()[:8] == PNG_MAGIC
    from cosim.ship_run import read_ship_csv
    mono = read_ship_csv(outdir / "ship_monolithic.csv")
    cosim = read_ship_csv(outdir / "ship_cosim.csv")
    for table in (mono, cosim):
        for column in ("time", "x", "z", "pitch", "vx", "ridge_fx", "ridge_fz", "level_ice_fx",
                       "thrust"):
            assert np.all(np.isfinite(table[column]))
    assert np.allclose(cosim["time"], np.arange(6) * 0.01)
    # the ship keeps its Table 9 speed over 50 ms (self-propelled in level ice)
    assert abs(cosim["vx"][-1] - 0.37) < 1e-3 and abs(mono["vx"][-1] - 0.37) < 1e-3
    out = capsys.readouterr().out
    assert "RMS difference" in out and "ship_demo.png" in out


@pytest.mark.parametrize("argv", [
    ["rubble", "--n", "-3"],
    ["rubble", "--n", "0"],
    ["rubble", "--thickness", "nan"],
    ["rubble", "--thickness", "-0.02"],
    ["rubble", "--seed", "-1"],
    ["rubble", "--box-length", "0.1"],  # box option with the polygon shape
    ["rubble", "--shape", "box", "--box-width", "0"],
])
def test_bad_rubble_argument_exits_nonzero_without_writing(tmp_path, argv, capsys):
    figure = tmp_path / "hist.png"
    assert main(argv + ["-o", str(figure)]) == 2
    assert list(tmp_path.iterdir()) == []
    assert "error" in capsys.readouterr().err


def test_unknown_shape_and_suffix_rejected(tmp_path):
    with pytest.raises(SystemExit) as exc:  # argparse choices
        main(["rubble", "--shape", "sphere", "-o", str(tmp_path / "a.png")])
    assert exc.value.code != 0
    assert main(["rubble", "-o", str(tmp_path / "a.jpg")]) == 2
    assert list(tmp_path.iterdir()) == []


def test_demo_refuses_a_file_as_outdir(tmp_path):
    target = tmp_path / "taken"
    target.write_text("x")
    assert main(["demo", "-o", str(target)]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]
