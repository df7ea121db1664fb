"""The SSP that ``ridge ship --ssp`` writes, as the SSP hosts read it (issue 32): one parameter
set name (ecos groups the sets by name and applies one only with ``--parameterSet``), the FMUs'
start values equal to those parameters (a host that applies no set runs the scene), no
``ssv:String`` (OMSimulator drops them), OMSimulator's ``org.openmodelica`` system annotation,
and the master the file assumes stated in it. With ecos installed (its ``ecos`` CLI: on PATH,
``$RIDGE_ECOS``, or the ``ecospy`` package), the written SSP runs in ecos and gives the fmpy
master's Jacobi curve.
"""
from __future__ import annotations

import csv
import importlib.util
import os
import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

from ridge_cosim.osp import (SSP_MASTER_ANNOTATION, SSP_PARAMETER_SET, ecos_command,
                             ssp_host_problems, write_ssp)
from ridge_cosim.ship_run import build_ship_fmus, run_ship, ship_network
from dem_core.config.scene import load_scene
from tests.support.shipped import SHIP_SMALL_SCENE, SHIP_SMALL_RIDGE

SCENE = SHIP_SMALL_SCENE
RIDGE = SHIP_SMALL_RIDGE
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
      "ridge": "urn:ice-ridge-dem:ssp"}
STEP = 0.01


@pytest.fixture(scope="module")
def scene():
    return load_scene(SCENE)


@pytest.fixture(scope="module")
def jacobi_fmus(scene, tmp_path_factory):
    return build_ship_fmus(scene, RIDGE, tmp_path_factory.mktemp("jacobi_fmus"),
                           coupling="jacobi")


@pytest.fixture(scope="module")
def jacobi_ssp(scene, jacobi_fmus, tmp_path_factory):
    network = ship_network(scene, jacobi_fmus, coupling="jacobi")
    return write_ssp(network, tmp_path_factory.mktemp("ssp") / "ship.ssp", name=scene.name,
                     stop_time=1.0, step=STEP, coupling="jacobi"), network


def _ssd(path):
    with zipfile.ZipFile(path) as archive:
        return ElementTree.fromstring(archive.read("SystemStructure.ssd"))


def _start_values(path, source):
    """{variable: start value text} of the FMU ``source`` inside the SSP ``path``."""
    import io
    with zipfile.ZipFile(path) as archive:
        with zipfile.ZipFile(io.BytesIO(archive.read(source))) as fmu:
            md = ElementTree.fromstring(fmu.read("modelDescription.xml"))
    return {v.get("name"): v[0].get("start") for v in md.iter("ScalarVariable")}


def test_one_parameter_set_name_start_values_no_strings_and_the_annotations(jacobi_ssp):
    from fmpy.ssp.ssd import read_ssd
    path, network = jacobi_ssp
    read_ssd(str(path))             # validates against the SSP 1.0 schema
    root = _ssd(path)
    system = root.find("ssd:System", NS)
    sets = system.findall("ssd:Elements/ssd:Component/ssd:ParameterBindings/ssd:ParameterBinding/"
                          "ssd:ParameterValues/ssv:ParameterSet", NS)
    assert len(sets) >= 4 and {s.get("name") for s in sets} == {SSP_PARAMETER_SET}
    assert not root.findall(".//ssv:String", NS)
    # every value set is the FMU's own start value: a host that applies no set gets the scene
    checked = 0
    for component in system.findall("ssd:Elements/ssd:Component", NS):
        variables = _start_values(path, component.get("source"))
        for parameter in component.findall(".//ssv:Parameter", NS):
            value = parameter[0].get("value")
            start = variables[parameter.get("name")]
            if parameter[0].tag.endswith("Real"):   # the modelDescription prints 15 digits
                assert float(start) == pytest.approx(float(value), rel=1e-14, abs=1e-300), \
                    parameter.get("name")
            else:
                assert str(start).lower() == value.lower(), parameter.get("name")
            checked += 1
        if component.get("name") == "ridge":   # the string parameter: left at its start value
            assert variables["motion"] == "constant_velocity"
    assert checked >= 20
    assert float(_start_values(path, "resources/Propeller.fmu")["n"]) == \
        pytest.approx(network._constants[0][2], rel=1e-14)
    # OMSimulator's annotation on the root system, and the master the file assumes
    master = system.find("ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/"
                         "oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", NS)
    assert master is not None and master.get("description") == "oms-ma"
    assert float(master.get("stepSize")) == STEP
    ours = system.find(f"ssd:Annotations/ssc:Annotation[@type='{SSP_MASTER_ANNOTATION}']/"
                       f"ridge:Master", NS)
    assert ours.get("coupling") == "jacobi" and ours.get("parameterSet") == SSP_PARAMETER_SET
    assert "constant_velocity" in ours.text and "Gauss-Seidel" in ours.text
    assert system.get("description") == ours.text


def test_the_host_check_finds_what_the_hosts_would_trip_on(jacobi_ssp):
    path, _ = jacobi_ssp
    with zipfile.ZipFile(path) as archive:
        text = archive.read("SystemStructure.ssd").decode("utf-8")
    assert ssp_host_problems(text) == []
    # as written before issue 32: sets named per component, a string, no annotations
    old = text.replace('name="scene"', 'name="ship"', 1).replace(
        '<ssv:Real value="0.37" />', '<ssv:String value="x" />', 1)
    old = old[:old.index("<ssd:Annotations>")] + old[old.index("</ssd:Annotations>") +
                                                     len("</ssd:Annotations>"):]
    problems = " | ".join(ssp_host_problems(old))
    for expected in ("named ['ship']", "ssv:String", "org.openmodelica", SSP_MASTER_ANNOTATION):
        assert expected in problems
    # another prefix for the same namespace: valid XML, but ecos reads literal names
    other = text.replace("xmlns:ssv=", "xmlns:v=").replace("<ssv:", "<v:").replace("</ssv:",
                                                                                    "</v:")
    assert "prefix ssv:" in " | ".join(ssp_host_problems(other))


def test_a_gauss_seidel_ssp_says_so_and_a_string_off_the_start_value_is_refused(
        scene, jacobi_fmus, ship_small_fmus, tmp_path):
    # the Jacobi-built ridge FMU starts at motion = constant_velocity: a Gauss-Seidel network
    # asks for hermite, which only an ssv:String could carry
    network = ship_network(scene, jacobi_fmus, coupling="gauss-seidel")
    with pytest.raises(ValueError, match=r"ridge\.motion = 'hermite'.*OMSimulator drops"):
        write_ssp(network, tmp_path / "gs.ssp", coupling="gauss-seidel")
    assert not (tmp_path / "gs.ssp").exists()
    path = write_ssp(ship_network(scene, ship_small_fmus, coupling="gauss-seidel"),
                     tmp_path / "gs.ssp",
                     step=STEP, coupling="gauss-seidel")
    root = _ssd(path)
    ours = root.find(f"ssd:System/ssd:Annotations/ssc:Annotation[@type='{SSP_MASTER_ANNOTATION}']"
                     f"/ridge:Master", NS)
    assert (ours.get("coupling"), ours.get("order"), ours.get("inputExtrapolation")) == \
        ("gauss-seidel", "ship first", "false")
    assert "hermite" in ours.text and "--coupling jacobi" in ours.text
    assert _start_values(path, "resources/Ridge.fmu")["motion"] == "hermite"
    extrapolation = root.findall(".//ssv:Parameter[@name='input_extrapolation']/ssv:Boolean", NS)
    assert extrapolation and {b.get("value") for b in extrapolation} == {"false"}


@pytest.mark.parametrize("master", [None, "gauss-seidel"])
def test_ridge_ship_writes_the_ssp_for_a_jacobi_master_unless_told(master, tmp_path, capsys):
    """`ridge ship --mode cosim --ssp` (a Gauss-Seidel run, the default coupling) writes the SSP
    for a Jacobi master by default, FMUs included (the ridge starts at constant_velocity, its
    Jacobi setting, so a host applying no parameter set runs it as a Jacobi master should);
    --ssp-master gauss-seidel writes the run's own system (hermite)."""
    from ridge_cli import main as cli
    ssp = tmp_path / "ship.ssp"
    argv = ["ship", str(SCENE), "--mode", "cosim", "--max-time", "0.02", "-o",
            str(tmp_path / "ship.csv"), "--ssp", str(ssp)]
    assert cli.main(argv + (["--ssp-master", master] if master else [])) == 0
    expected = master or "jacobi"
    assert f"written for a {expected} master" in capsys.readouterr().err
    ours = _ssd(ssp).find(f"ssd:System/ssd:Annotations/ssc:Annotation"
                          f"[@type='{SSP_MASTER_ANNOTATION}']/ridge:Master", NS)
    assert ours.get("coupling") == expected
    motion = _start_values(ssp, "resources/Ridge.fmu")["motion"]
    assert motion == ("constant_velocity" if expected == "jacobi" else "hermite")


def test_ssp_master_needs_an_ssp(tmp_path, capsys):
    from ridge_cli import main as cli
    assert cli.main(["ship", str(SCENE), "--max-time", "0.02", "-o", str(tmp_path / "s.csv"),
                     "--ssp-master", "jacobi"]) == 2
    assert "--ssp-master: only with --ssp" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def _ecos_binary():
    """The ecos CLI: ``$RIDGE_ECOS``, ``ecos`` on PATH, or the ``ecospy`` package's binary
    (the ``test`` extra installs ecospy and tbb); None when there is none."""
    found = os.environ.get("RIDGE_ECOS") or shutil.which("ecos")
    if not found:
        spec = importlib.util.find_spec("ecospy")
        if spec is not None and spec.origin:
            candidate = Path(spec.origin).parent / "binaries" / "ecos"
            found = str(candidate) if candidate.exists() else None
    return Path(found).resolve() if found else None


def _ecos(workdir):
    """The ecos binary, made executable (the wheel installs it without the mode bit: then a
    copy), and the environment it runs in (tbb's library folder: pip's libtbb in the venv's
    lib/)."""
    binary = _ecos_binary()
    if not os.access(binary, os.X_OK):
        copy = workdir / "ecos"
        shutil.copyfile(binary, copy)
        copy.chmod(0o755)
        source, binary = binary, copy
    else:
        source = binary
    env = dict(os.environ)
    for folder in source.parents:
        if any(folder.glob("lib/libtbb.so*")):
            env["LD_LIBRARY_PATH"] = os.pathsep.join(
                [str(folder / "lib")] + [p for p in [env.get("LD_LIBRARY_PATH")] if p])
            break
    return binary, env


def _ecos_vx(binary, env, ssp, workdir, stop, *, parameter_set: bool):
    workdir.mkdir()
    command = ecos_command(ssp, STEP, stop).split()
    command[0] = str(binary)
    if not parameter_set:
        command = command[:-2]
    run = subprocess.run(command, cwd=workdir, env=env, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    (result,) = workdir.glob("*.csv")
    with open(result, encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    head = [h.strip() for h in rows[0]]
    t, vx = head.index("time"), head.index("ship::state.vx[REAL]")
    return (np.array([float(r[t]) for r in rows[1:]]),
            np.array([float(r[vx]) for r in rows[1:]]))


@pytest.mark.skipif(_ecos_binary() is None, reason="ecos (ecospy's CLI) not installed")
def test_ecos_runs_the_written_ssp_as_the_fmpy_master_does(scene, jacobi_fmus, jacobi_ssp,
                                                           tmp_path):
    binary, env = _ecos(tmp_path)
    path, _ = jacobi_ssp
    stop = 0.1
    reference = run_ship(scene, RIDGE, mode="cosim", coupling="jacobi", step=STEP,
                         max_time=stop, fmus=jacobi_fmus)
    for parameter_set in (True, False):   # the start values carry the scene too
        t, vx = _ecos_vx(binary, env, path, tmp_path / f"set_{parameter_set}", stop,
                         parameter_set=parameter_set)
        # ecos writes the values at the start of each step: rows 0 .. stop - STEP
        ours = np.interp(t, reference["time"], reference["vx"])
        assert len(t) >= 9 and np.max(np.abs(vx - ours)) < 1e-6, (parameter_set, vx - ours)
