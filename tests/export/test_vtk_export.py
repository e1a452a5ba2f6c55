"""The ParaView series of a run (``--export vtk``): ``particles.pvd`` and
``vtk/NNNNN.vtp``, read back with VTK's own XML reader and compared with the npz."""
from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from icemelt.app import cli
from interop_scene import SCENE

pytest.importorskip("vtkmodules", reason="vtk is not installed (pip install 'icemelt[vtk]')")
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader  # noqa: E402




def _read_vtp(path):
    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    poly = r.GetOutput()
    pd = poly.GetPointData()
    arrays = {pd.GetArrayName(i): vtk_to_numpy(pd.GetArray(i)) for i in range(pd.GetNumberOfArrays())}
    return vtk_to_numpy(poly.GetPoints().GetData()), poly.GetNumberOfVerts(), arrays


def _pvd(run):
    root = ET.parse(run / "particles.pvd").getroot()
    assert root.get("type") == "Collection"
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


def _check_series(run, frames, fps=30.0):
    assert _pvd(run) == [(f / fps, f"vtk/{f:05d}.vtp") for f in frames]
    for f in frames:
        x, n_verts, arrays = _read_vtp(run / "vtk" / f"{f:05d}.vtp")
        with np.load(run / "particles" / f"{f:05d}.npz") as d:
            np.testing.assert_array_equal(x, d["x"])
            assert n_verts == len(d["x"])
            np.testing.assert_array_equal(arrays["temperature"], d["T"])
            np.testing.assert_array_equal(arrays["kind"], d["kind"])
            np.testing.assert_array_equal(arrays["velocity"], d["v"])
            np.testing.assert_array_equal(arrays["density"], d["rho"])
            np.testing.assert_array_equal(arrays["body_id"], d["body"])
            ice = d["kind"] == 2
            assert ice.any() and np.all(d["body"][ice] >= 0) and np.all(d["body"][~ice] == -1)


def _run(tmp_path, *extra) -> Path:
    scene = tmp_path / "interop.yaml"
    scene.write_text(SCENE)
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "out"), "--export", "npz,vtk",
                     "--quiet", *extra]) == 0
    return tmp_path / "out" / "interop"


def test_series_equals_the_particle_files(tmp_path):
    run = _run(tmp_path)
    _check_series(run, range(4))
    v = [_read_vtp(run / "vtk" / f"{f:05d}.vtp")[2]["velocity"] for f in (0, 3)]
    assert np.abs(v[1]).max() > np.abs(v[0]).max()  # frames differ: the water falls


def test_resume_and_export_command(tmp_path, capsys):
    run = _run(tmp_path, "--frames", "2")
    _check_series(run, range(3))
    assert cli.main(["run", "--resume", str(run), "--frames", "3", "--quiet"]) == 0
    _check_series(run, range(4))
    first = (run / "vtk" / "00002.vtp").read_bytes()
    # the export command rebuilds the same series from the particle files alone
    for p in (run / "vtk").iterdir():
        p.unlink()
    (run / "particles.pvd").unlink()
    assert cli.main(["export", str(run), "--format", "vtk"]) == 0
    assert "exported 4 frames (vtk)" in capsys.readouterr().out
    _check_series(run, range(4))
    assert (run / "vtk" / "00002.vtp").read_bytes() == first


def test_writer_resume_keeps_earlier_files_only(tmp_path):
    from icemelt.export.vtk_series import VtkSeriesWriter

    a = {"x": np.zeros((2, 3), np.float32), "v": np.zeros((2, 3), np.float32),
         "T": np.zeros(2, np.float32), "kind": np.zeros(2, np.int32), "obj": np.zeros(2, np.int32),
         "rho": np.ones(2, np.float32)}
    w = VtkSeriesWriter(tmp_path, 10.0)
    for f in range(4):
        w.write_frame(f, a)
    VtkSeriesWriter(tmp_path, 10.0, resume_frame=1)
    assert _pvd(tmp_path) == [(0.0, "vtk/00000.vtp"), (0.1, "vtk/00001.vtp")]
    assert sorted(p.name for p in (tmp_path / "vtk").iterdir()) == ["00000.vtp", "00001.vtp"]
    _, _, arrays = _read_vtp(tmp_path / "vtk" / "00001.vtp")
    assert arrays["body_id"].tolist() == [-1, -1]  # frame files without body ids
    VtkSeriesWriter(tmp_path, 10.0)  # a new run: the old series goes
    assert _pvd(tmp_path) == [] and not list((tmp_path / "vtk").iterdir())


def test_missing_vtk_is_one_line(tmp_path, monkeypatch, capsys):
    for name in ("vtkmodules", "vtkmodules.util", "vtkmodules.util.numpy_support",
                 "vtkmodules.vtkCommonCore", "vtkmodules.vtkCommonDataModel",
                 "vtkmodules.vtkIOXML"):
        monkeypatch.setitem(sys.modules, name, None)  # importing it raises ImportError
    scene = tmp_path / "interop.yaml"
    scene.write_text(SCENE)
    rc = cli.main(["run", str(scene), "--out", str(tmp_path / "out"), "--export", "npz,vtk",
                   "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == cli.EXIT_USAGE
    assert len(err) == 1 and "pip install 'icemelt[vtk]'" in err[0]
    assert not (tmp_path / "out" / "interop" / "log.jsonl").exists()
