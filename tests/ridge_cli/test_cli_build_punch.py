"""`ridge build` and `ridge punch`: files written, bad input refused with the field named and no
output file, damaged / wrong-version ridge files refused, --help, VTK output."""
from __future__ import annotations

import struct
import zipfile

import numpy as np
import pytest

from dem_core.io.ridgefile import load_ridge
from ridge_cli import main as cli
from tests.support.scene_blocks import CLI_TINY_SCENE as SCENE


def test_build_writes_a_valid_ridge_file(tiny_punch_ridge_file):
    ridge = load_ridge(tiny_punch_ridge_file)
    assert ridge.metadata["scene"] == "cli_tiny" and ridge.metadata["seed"] == 4
    creation = ridge.metadata["creation"]
    assert creation["terminated_by"] == "max_time"
    assert creation["n_particles"] == ridge.n_bodies > 0
    assert creation["simulated_time"] == pytest.approx(0.6, abs=2 * creation["dt"])
    assert sorted(p.name for p in tiny_punch_ridge_file.parent.iterdir()) == ["ridge.npz"]


def test_build_summary_compares_the_top_width_at_the_ice_underside(tiny_punch_ridge_file):
    from ridge_cli.cmd_build import summary
    creation = load_ridge(tiny_punch_ridge_file).metadata["creation"]
    # the rubble fills the profile from the ice underside z_u = -rho_i/rho_w h = -4.5 mm down:
    # the profile's width there is 0.50 + (4.5 / 80) (0.35 - 0.50) m, not the 0.50 m at z = 0
    width_underside = 0.50 + 0.0045 / 0.08 * (0.35 - 0.50)
    assert creation["target_width_ice_underside"] == pytest.approx(width_underside, rel=1e-12)
    text = summary(creation)
    # one line of the creation's own figures; the comparison with the target is the measured
    # profile's table only
    assert f"width at ice underside {creation['width_ice_underside']:.4g} m," in text
    assert "target" not in text and len(text.splitlines()) == 2


def test_punch_with_ridge_writes_csv_and_plot(tiny_punch_scene_file, tiny_punch_ridge_file,
                                              tmp_path, capsys):
    csv, png = tmp_path / "out.csv", tmp_path / "out.png"
    assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge", str(tiny_punch_ridge_file),
                     "-o", str(csv), "--plot", str(png)]) == 0
    assert "wrote" in capsys.readouterr().out
    lines = [ln for ln in csv.read_text().splitlines() if not ln.startswith("#")]
    header = lines[0].split(",")
    assert header[:5] == ["time", "depth", "force", "force_open_water", "force_net"]
    data = np.loadtxt(lines[1:], delimiter=",")
    assert data.shape[0] > 10 and np.all(np.isfinite(data))
    np.testing.assert_allclose(data[:, 4], data[:, 2] - data[:, 3], rtol=1e-8, atol=1e-8)
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv", "out.png"]


def test_punch_checkpoint_is_removed_after_the_csv_and_bad_options_refused(
        tiny_punch_scene_file, tiny_punch_ridge_file, tmp_path, capsys):
    csv, ckpt = tmp_path / "c.csv", tmp_path / "state.npz"
    assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge", str(tiny_punch_ridge_file),
                     "-o", str(csv),
                     "--checkpoint", str(ckpt), "--checkpoint-every", "0.001", "-q"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.csv"]
    for args, word in ((["--checkpoint", str(tmp_path / "s.txt")], ".npz"),
                       (["--checkpoint", str(ckpt), "--checkpoint-every", "0"],
                        "--checkpoint-every"),
                       (["--checkpoint", str(ckpt), "--checkpoint-every", "nan"],
                        "--checkpoint-every")):
        assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge",
                         str(tiny_punch_ridge_file), "-o",
                         str(tmp_path / "x.csv"), "-q", *args]) == 2
        assert word in capsys.readouterr().err
    ckpt.write_bytes(b"not a checkpoint")
    assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge", str(tiny_punch_ridge_file),
                     "-o", str(tmp_path / "x.csv"), "-q", "--checkpoint", str(ckpt)]) == 2
    assert "state.npz" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.csv", "state.npz"]


def test_build_checkpoint_is_removed_after_the_ridge_file(tiny_punch_scene_file,
                                                          tiny_punch_ridge_file, tmp_path, capsys):
    out, ckpt = tmp_path / "r.npz", tmp_path / "b_ckpt.npz"
    assert cli.main(["build", str(tiny_punch_scene_file), "-o", str(out), "--checkpoint", str(ckpt),
                     "--checkpoint-every", "0.0001", "-q", "--allow-short"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]
    a, b = load_ridge(out), load_ridge(tiny_punch_ridge_file)
    for name in b.arrays:
        np.testing.assert_array_equal(a.arrays[name], b.arrays[name], err_msg=name)
    assert cli.main(["build", str(tiny_punch_scene_file), "-o", str(out), "--checkpoint", str(out),
                     "-q"]) == 2
    assert "another file" in capsys.readouterr().err


def test_punch_without_ridge_builds_first_and_writes_vtk(tiny_punch_scene_file, tmp_path):
    csv, vtk = tmp_path / "o.csv", tmp_path / "vtk"
    assert cli.main(["punch", str(tiny_punch_scene_file), "-o", str(csv), "--vtk", str(vtk),
                     "--vtk-every", "400", "-q", "--allow-short"]) == 0
    assert csv.is_file()
    names = sorted(p.name for p in vtk.iterdir())
    assert "cli_tiny_build.pvd" in names and "cli_tiny_punch.pvd" in names
    assert any(n.startswith("cli_tiny_punch_punch_") and n.endswith(".vtp") for n in names)
    assert any(n.startswith("cli_tiny_punch_particles_") for n in names)


def test_damaged_and_wrong_version_ridge_files_are_refused(tiny_punch_scene_file,
                                                           tiny_punch_ridge_file, tmp_path, capsys):
    damaged = tmp_path / "damaged.npz"
    raw = bytearray(tiny_punch_ridge_file.read_bytes())
    # flip bytes inside the stored data of the vertices (a fixed offset such as the file's
    # middle can land in a zip local header's extra field, which readers ignore: no damage)
    info = zipfile.ZipFile(tiny_punch_ridge_file).getinfo("vertices.npy")
    name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26:
                                                    info.header_offset + 30])
    mid = info.header_offset + 30 + name_len + extra_len + info.compress_size // 2
    raw[mid:mid + 16] = bytes(b ^ 0xFF for b in raw[mid:mid + 16])
    damaged.write_bytes(bytes(raw))
    out = tmp_path / "x.csv"
    assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge", str(damaged), "-o", str(out),
                     "-q"]) == 2
    err = capsys.readouterr().err
    assert "damaged.npz" in err and ("corrupted" in err or "checksum" in err)
    assert not out.exists()

    old = tmp_path / "old.npz"
    with np.load(tiny_punch_ridge_file, allow_pickle=False) as npz:
        entries = {k: npz[k] for k in npz.files}
    entries["format_version"] = np.array(99, dtype=np.int64)
    with zipfile.ZipFile(old, "w") as zf:   # same layout as np.savez
        for name, arr in entries.items():
            with zf.open(name + ".npy", "w") as fh:
                np.lib.format.write_array(fh, arr, allow_pickle=False)
    assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge", str(old), "-o", str(out),
                     "-q"]) == 2
    err = capsys.readouterr().err
    assert "format_version 99" in err
    assert not out.exists()


@pytest.mark.parametrize("command", ["build", "punch"])
@pytest.mark.parametrize("edit, field", [
    (("keel_height = 0.08", "keel_height = -0.08"), "ridge.keel_height"),
    (("void_fraction = 0.62", "void_fraction = 1.5"), "ridge.void_fraction"),
    (("mass = 2.0", "mass = nan"), "punch.mass"),
    (("frac = 0.2", "frac = 0.2\nfrac_typo = 1"), "ridge.frac_typo"),
])
def test_bad_scene_exits_nonzero_naming_the_field_and_writes_nothing(command, edit, field,
                                                                     tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENE.replace(*edit))
    out = tmp_path / ("r.npz" if command == "build" else "o.csv")
    assert cli.main([command, str(bad), "-o", str(out), "-q"]) == 2
    assert field in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_bad_options_refused(tiny_punch_scene_file, tmp_path, capsys):
    out = tmp_path / "r.npz"
    assert cli.main(["build", str(tiny_punch_scene_file), "-o", str(out), "--seed", "-1",
                     "-q"]) == 2
    assert "--seed" in capsys.readouterr().err
    assert cli.main(["build", str(tiny_punch_scene_file), "-o", str(out), "--vtk-every", "5",
                     "-q"]) == 2
    assert "--vtk" in capsys.readouterr().err
    assert cli.main(["punch", str(tiny_punch_scene_file), "-o", str(tmp_path / "o.txt"), "-q"]) == 2
    assert ".csv" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("command, words", [
    ("build", ["d_max", "RIDGE.npz", "--seed", "--vtk", "--checkpoint", "continue from it"]),
    ("punch", ["force_open_water", "force_net", "--ridge", "--plot", "eq. 45", "--checkpoint",
               "continue from it"]),
])
def test_help_is_truthful(command, words, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([command, "--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for word in words:
        assert word in text


def test_punch_frac_and_sleep_speed_options(tiny_punch_scene_file, tiny_punch_ridge_file, tmp_path,
                                            capsys,
                                             monkeypatch):
    """--frac scales the DEM step (dt = frac sqrt(m/k)), so the rows, each the mean over
    output.csv_every steps, are spaced in proportion to it; --sleep-speed reaches the engine's
    scene, and so does --contact-reuse; bad values are refused in one line."""
    from dem_core import punch as punch_module
    from dem_core.punch import read_punch_csv

    def spacing(csv):
        return float(np.median(np.diff(read_punch_csv(csv)["time"])))

    plain, coarse = tmp_path / "plain.csv", tmp_path / "coarse.csv"
    assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge", str(tiny_punch_ridge_file),
                     "-o", str(plain), "-q"]) == 0
    seen = []
    real = punch_module.run_punch

    def spy(scene, *args, **kwargs):
        seen.append((scene.ridge.frac, scene.ridge.sleep_speed, scene.ridge.contact_reuse))
        return real(scene, *args, **kwargs)
    monkeypatch.setattr(punch_module, "run_punch", spy)
    assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge", str(tiny_punch_ridge_file),
                     "-o", str(coarse),
                     "--frac", "0.3", "--sleep-speed", "0.01", "--contact-reuse", "0.05",
                     "-q"]) == 0
    assert seen == [(0.3, 0.01, 0.05)]
    assert spacing(coarse) / spacing(plain) == pytest.approx(0.3 / 0.2, rel=1e-6)  # scene: 0.2
    capsys.readouterr()
    for option, value in (("--frac", "0"), ("--frac", "1.5"), ("--sleep-speed", "-1"),
                          ("--sleep-speed", "nan"), ("--contact-reuse", "2"),
                          ("--contact-reuse", "-0.1")):
        assert cli.main(["punch", str(tiny_punch_scene_file), "--ridge",
                         str(tiny_punch_ridge_file), "-o",
                         str(tmp_path / "bad.csv"), option, value, "-q"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and option in err
    assert not (tmp_path / "bad.csv").exists()
