"""Files for other tools: a USD stage (Blender, Houdini) and a ParaView series.

``--export usd`` writes ``run.usdc`` (:mod:`icemelt.export.usd`), ``--export vtk`` writes
``vtk/NNNNN.vtp`` and ``particles.pvd`` (:mod:`icemelt.export.vtk_series`), for the same
frames as the particle files. :class:`InteropExports` is the per-frame part of
``icemelt run`` (called by :class:`icemelt.render.FrameOutputs`); :func:`export_run`
makes the same files for a finished run from its ``particles/NNNNN.npz``. The USD
surfaces are marching-cubes meshes, which need a running Taichi.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from icemelt.export.errors import ExportError
from icemelt.io.atomic import named_errors
from icemelt.sim.builder import object_mesh
from icemelt.export.usd import import_pxr
from icemelt.export.vtk_series import import_vtk
from icemelt.export.usd import SKY_FILE, USD_FILE
from icemelt.export.vtk_series import PVD_FILE, series_files
from icemelt.render.frames import SURFACE_KINDS
from icemelt.render.rerender import load_run
from icemelt.surface import surfaces_by_kind
from icemelt.export.usd import UsdStageWriter
from icemelt.export.vtk_series import VtkSeriesWriter

log = logging.getLogger(__name__)

#: Export names of the formats for other tools.
INTEROP_FORMATS = ("usd", "vtk")


def solid_meshes(loaded) -> List[Tuple[str, object]]:
    """(name, trimesh.Trimesh in world coordinates, m) of every solid object; the name
    is the object's ``name`` or ``object<index>``."""

    out = []
    for i, (obj, path) in enumerate(zip(loaded.scene.objects, loaded.mesh_paths())):
        if obj.kind == "solid":
            out.append((obj.name or f"object{i}", object_mesh(obj, path)))
    return out


def check_formats(formats: Iterable[str]) -> List[str]:
    """``formats`` without repeats; ExportError for a name not in INTEROP_FORMATS or a
    package that is not installed."""
    formats = list(dict.fromkeys(formats))
    bad = [f for f in formats if f not in INTEROP_FORMATS]
    if bad:
        raise ExportError(f"unknown export format {bad[0]!r}; choose {', '.join(INTEROP_FORMATS)}")
    if "usd" in formats:

        import_pxr()
    if "vtk" in formats:

        import_vtk()
    return formats


class InteropExports:
    """USD and VTK files of a run, frame by frame. The files are opened at the first
    :meth:`write`, so an earlier run's outputs can be cleared after construction;
    ``resume_frame`` continues the files of an interrupted run after that frame."""

    def __init__(self, loaded, run_root, formats: Iterable[str] = (), *,
                 resume_frame: Optional[int] = None):
        self.formats = check_formats(formats)
        self.loaded = loaded
        self.root = Path(run_root)
        self.resume_frame = resume_frame
        self.usd = None
        self.vtk = None

    @property
    def active(self) -> bool:
        return bool(self.formats)

    @property
    def needs_surfaces(self) -> bool:
        return "usd" in self.formats

    def _open(self) -> None:
        if "usd" in self.formats and self.usd is None:

            self.usd = UsdStageWriter(self.root, self.loaded, solid_meshes(self.loaded),
                                      resume_frame=self.resume_frame)
        if "vtk" in self.formats and self.vtk is None:

            self.vtk = VtkSeriesWriter(self.root, self.loaded.scene.time.fps,
                                       resume_frame=self.resume_frame)

    def write(self, frame: int, arrays: Mapping[str, np.ndarray],
              surfaces: Optional[Mapping[str, object]] = None) -> List[Path]:
        """Add frame ``frame``; ``surfaces`` {"ice", "water": trimesh.Trimesh} is needed
        for usd. Returns the files written."""
        if not self.formats:
            return []
        self._open()
        out = []
        if self.usd is not None:
            with named_errors(self.usd.path):
                out.append(self.usd.write_frame(frame, arrays, surfaces))
        if self.vtk is not None:
            out.append(self.vtk.write_frame(frame, arrays))
        return out


def remove_stale(run_root) -> int:
    """Delete the USD stage, sky texture, .pvd and vtk/NNNNN.vtp of an earlier run;
    returns how many files went."""

    root = Path(run_root)
    files = [root / USD_FILE, root / SKY_FILE, root / PVD_FILE] + [p for _, p in series_files(root)]
    gone = 0
    for p in files:
        if p.is_file():
            p.unlink()
            gone += 1
    return gone


# ---------------------------------------------------------------------- export


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_run` wrote: the frames and the main file of each format."""

    frames: Tuple[int, ...]
    files: Dict[str, Path]


def _read_frame(path) -> Dict[str, np.ndarray]:
    with np.load(path) as d:
        arrays = {k: np.asarray(d[k]) for k in ("x", "v", "kind", "obj", "rho", "T")}
        if "body" in d.files:
            arrays["body"] = np.asarray(d["body"])
    return arrays


def export_run(run_root, formats: Sequence[str]) -> ExportResult:
    """Write ``formats`` (usd, vtk) for a finished run from its particles/NNNNN.npz
    and scene.yaml, without simulating; earlier files of these formats are replaced.
    Needs a running Taichi for usd (surfaces)."""

    formats = check_formats(formats)
    loaded, frames = load_run(run_root)
    exports = InteropExports(loaded, run_root, formats)
    scene = loaded.scene
    no_body = False
    for frame, npz in frames:
        arrays = _read_frame(npz)
        no_body = no_body or "body" not in arrays
        surfaces = None
        if exports.needs_surfaces:
            surfaces = surfaces_by_kind(arrays, scene.spacing, scene.surface.grid_spacing,
                                        kinds=SURFACE_KINDS)
        exports.write(frame, arrays, surfaces)
        log.info("exported frame %d (%s)", frame, ", ".join(formats))
    if no_body and "vtk" in formats:
        log.warning("the particle files of %s hold no body ids; body_id is -1 in the .vtp files",
                    run_root)
    files = {}
    if exports.usd is not None:
        files["usd"] = exports.usd.path
    if exports.vtk is not None:
        files["vtk"] = exports.vtk.pvd
    return ExportResult(frames=tuple(f for f, _ in frames), files=files)
