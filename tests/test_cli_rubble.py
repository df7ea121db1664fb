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


def test_demo_writes_figure_and_csv(tmp_path, capsys):
    outdir = tmp_path / "demo"
    assert main(["demo", "-o", str(outdir)]) == 0
    assert sorted(p.name for p in outdir.iterdir()) == ["rubble_histogram.png", "rubble_pieces.csv"]
    assert (outdir / "rubble_histogram.png").read_bytes()[:8] == PNG_MAGIC
    table = np.genfromtxt(outdir / "rubble_pieces.csv", delimiter=",", names=True)
    assert len(table) == 1225
    assert np.all((table["n_edges"] >= 4) & (table["n_edges"] <= 8))
    assert np.all(table["thickness_m"] == 0.02)
    # a prism's volume lies between half its AABB volume (4 edges, §3.4.2) and the full box
    box = table["width_m"] * table["length_m"] * table["thickness_m"]
    assert np.all((table["volume_m3"] > 0.5 * box) & (table["volume_m3"] < box))
    out = capsys.readouterr().out
    assert "rubble_histogram.png" in out and "rubble_pieces.csv" in out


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
