"""A ParaView time series of the particles: ``vtk/NNNNN.vtp`` plus ``particles.pvd``.

Each ``.vtp`` (VTK XML PolyData, binary, zlib) holds one output frame's particles,
domain walls left out, as points with one vertex cell each and the point arrays

    temperature (N,) float32 degC     kind (N,) int32 (0..3 = water air ice solid)
    velocity (N, 3) float32 m/s       density (N,) float32 kg/m^3
    body_id (N,) int32 (rigid ice body, -1 for none)

``particles.pvd`` lists every ``vtk/NNNNN.vtp`` present with its simulated time
(frame / scene.time.fps, s); it is rewritten (temporary file and rename) after every
frame, so it always matches the files. Written with the ``vtk`` package's standard
XML writer, imported only when this format is asked for.
"""
from __future__ import annotations

import errno
import logging
import re
from pathlib import Path
from typing import List, Mapping, Optional, Tuple
from xml.sax.saxutils import quoteattr

import numpy as np

from icemelt.export.errors import ExportError
from icemelt.io.atomic import atomic_file, atomic_write

log = logging.getLogger(__name__)

VTK_DIR = "vtk"
PVD_FILE = "particles.pvd"
_VTP = re.compile(r"^(\d{5,})\.vtp$")


def import_vtk():
    """(vtkPoints, vtkPolyData, vtkCellArray, vtkXMLPolyDataWriter, numpy_support);
    ExportError naming the pip extra when ``vtk`` is not installed."""
    try:
        from vtkmodules.util import numpy_support  # optional: the vtk extra
        from vtkmodules.vtkCommonCore import vtkPoints
        from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
        from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter
    except ImportError:
        raise ExportError("--export vtk needs the VTK Python package: "
                          "pip install 'icemelt[vtk]' (package vtk)") from None
    return vtkPoints, vtkPolyData, vtkCellArray, vtkXMLPolyDataWriter, numpy_support


def point_arrays(arrays: Mapping[str, np.ndarray]) -> Tuple[np.ndarray, dict]:
    """(x (N, 3) float32 m, {vtk array name: values}) of one frame, walls left out;
    ``arrays`` as from ``Particles.to_numpy()`` or a frame npz (``body`` optional)."""
    keep = np.asarray(arrays["obj"]) >= 0
    n = int(keep.sum())
    body = arrays.get("body")
    body = np.full(n, -1, np.int32) if body is None else np.asarray(body, np.int32)[keep]
    return (np.asarray(arrays["x"], np.float32).reshape(-1, 3)[keep], {
        "temperature": np.asarray(arrays["T"], np.float32)[keep],
        "kind": np.asarray(arrays["kind"], np.int32)[keep],
        "velocity": np.asarray(arrays["v"], np.float32).reshape(-1, 3)[keep],
        "density": np.asarray(arrays["rho"], np.float32)[keep],
        "body_id": body,
    })


def write_vtp(path, arrays: Mapping[str, np.ndarray]) -> Path:
    """Write one frame's particles as a ``.vtp`` (see module docstring), through a
    temporary file and a rename."""
    vtkPoints, vtkPolyData, vtkCellArray, Writer, nps = import_vtk()
    x, data = point_arrays(arrays)
    poly = vtkPolyData()
    pts = vtkPoints()
    pts.SetData(nps.numpy_to_vtk(np.ascontiguousarray(x), deep=True))
    poly.SetPoints(pts)
    n = len(x)
    # One vertex cell per point, so ParaView draws them with any representation.
    offsets = nps.numpy_to_vtkIdTypeArray(np.arange(n + 1, dtype=np.int64), deep=True)
    conn = nps.numpy_to_vtkIdTypeArray(np.arange(n, dtype=np.int64), deep=True)
    verts = vtkCellArray()
    verts.SetData(offsets, conn)
    poly.SetVerts(verts)
    for name, values in data.items():
        arr = nps.numpy_to_vtk(np.ascontiguousarray(values), deep=True)
        arr.SetName(name)
        poly.GetPointData().AddArray(arr)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def write_to(tmp: Path) -> None:
        w = Writer()
        w.SetFileName(str(tmp))
        w.SetInputData(poly)
        w.SetDataModeToAppended()
        w.SetCompressorTypeToZLib()
        if w.Write() != 1:  # VTK reports no reason; a full disk is the likely one
            raise OSError(errno.EIO, "the VTK writer could not write the file", str(path))

    return atomic_file(path, write_to, suffix=".vtp")


def series_files(root) -> List[Tuple[int, Path]]:
    """(frame, vtk/NNNNN.vtp) of a run folder, in frame order."""
    folder = Path(root) / VTK_DIR
    if not folder.is_dir():
        return []
    return sorted((int(m.group(1)), p) for p in folder.iterdir() if (m := _VTP.match(p.name)))


def write_pvd(root, fps: float) -> Path:
    """Rewrite ``root/particles.pvd`` listing every ``vtk/NNNNN.vtp`` at frame / fps (s)."""
    root = Path(root)
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for frame, p in series_files(root):
        rel = quoteattr(f"{VTK_DIR}/{p.name}")
        lines.append(f'    <DataSet timestep="{frame / fps!r}" group="" part="0" file={rel}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    text = "\n".join(lines).encode("utf-8")
    return atomic_write(root / PVD_FILE, lambda f: f.write(text))


class VtkSeriesWriter:
    """Writes ``root/vtk/NNNNN.vtp`` per frame and keeps ``root/particles.pvd`` current.
    A new series removes the ``.vtp`` files of an earlier run; ``resume_frame`` keeps
    those up to that frame instead."""

    def __init__(self, root, fps: float, *, resume_frame: Optional[int] = None):
        import_vtk()
        self.root = Path(root)
        self.fps = float(fps)
        gone = 0
        for frame, p in series_files(self.root):
            if resume_frame is None or frame > resume_frame:
                p.unlink()
                gone += 1
        if gone:
            log.info("removed %d .vtp files of an earlier run in %s", gone, self.root / VTK_DIR)
        self.pvd = write_pvd(self.root, self.fps)

    def write_frame(self, frame: int, arrays: Mapping[str, np.ndarray]) -> Path:
        """Write frame ``frame``'s particles and rewrite the index; returns the .vtp path."""
        path = write_vtp(self.root / VTK_DIR / f"{int(frame):05d}.vtp", arrays)
        write_pvd(self.root, self.fps)
        return path
