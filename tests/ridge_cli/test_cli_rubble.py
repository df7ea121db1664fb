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


def _valid_png(path):
    """The file is a PNG that PIL decodes in full: (width, height)."""
    from PIL import Image
    assert path.read_bytes()[:8] == PNG_MAGIC
    with Image.open(path) as image:
        assert image.format == "PNG"
        image.verify()
    with Image.open(path) as image:
        image.load()
        return image.size


def test_demo_runs_monolithic_and_cosimulated_and_compares(tmp_path, capsys):
    # 0.25 s: the bow meets the rubble at 0.153 s, so the parts carry a force
    outdir = tmp_path / "demo"
    assert main(["demo", "-o", str(outdir), "--max-time", "0.25", "-q"]) == 0
    assert sorted(p.name for p in outdir.iterdir()) == [
        "bottom_view_min_speed.png", "part_forces.png", "ship_cosim.csv", "ship_demo.png",
        "ship_monolithic.csv"]          # no staging folder left
    for name in ("ship_demo.png", "bottom_view_min_speed.png", "part_forces.png"):
        width, height = _valid_png(outdir / name)
        assert width > 400 and height > 200
    # the bottom view alone: wider than tall (the side view over it would double the height)
    width, height = _valid_png(outdir / "bottom_view_min_speed.png")
    assert width > 2 * height
    from ridge_cosim.ship_run import part_names_of, read_ship_csv
    from models.hull_loads import region_names
    mono = read_ship_csv(outdir / "ship_monolithic.csv")
    cosim = read_ship_csv(outdir / "ship_cosim.csv")
    for table in (mono, cosim):
        for column in ("time", "x", "z", "pitch", "vx", "ridge_fx", "ridge_fz", "level_ice_fx",
                       "thrust"):
            assert np.all(np.isfinite(table[column]))
    assert np.allclose(cosim["time"], np.arange(26) * 0.01)
    # the ship keeps its Table 9 speed over the first 50 ms (self-propelled in level ice)
    for table in (mono, cosim):
        k = int(np.argmin(np.abs(table["time"] - 0.05)))
        assert abs(table["vx"][k] - 0.37) < 1e-3
    # the per-part forces of the monolithic run (the hull's five parametric parts) sum to the
    # total ridge fx (and fz), as do the eight regions; the cosim CSV has only the totals
    parts = part_names_of(mono)
    assert parts == ["stern", "aft_body", "midbody", "forebody", "bow"]
    assert not part_names_of(cosim)
    scale = float(np.max(np.abs(mono["ridge_fx"])))
    assert scale > 0.05                        # N: the rubble pushes by 0.25 s
    for q in ("ridge_fx", "ridge_fz"):
        total = mono[q]
        for names in (parts, region_names()):
            summed = np.sum([mono[f"{q}_{name}"] for name in names], axis=0)
            # the CSV's 10 significant digits
            assert np.allclose(summed, total, rtol=0, atol=1e-8 * max(scale, 1.0))
    assert np.max(np.abs(mono["ridge_fx_bow"])) > 0.05
    out = capsys.readouterr().out
    assert "RMS difference" in out and "ship_demo.png" in out
    k = int(np.argmin(mono["vx"]))
    assert f"minimum surge speed {mono['vx'][k]:.4g} m/s at {mono['time'][k]:.3g} s" in out
    assert f"wrote {outdir / 'bottom_view_min_speed.png'}" in out
    assert f"wrote {outdir / 'part_forces.png'}" in out
    assert "ridge fx at the end" in out and "bow " in out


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
