"""One USD stage per run, ``run.usdc``, for Blender, Houdini and other DCC tools.

Stage conventions: z up, metres (``metersPerUnit`` 1), one time code per simulation
frame, ``timeCodesPerSecond`` = ``scene.time.fps``, so an output frame ``n`` is time
code ``n`` and plays at the scene's speed. Prims, under the default prim
``/<scene name>``::

    ice, water           Mesh, time-sampled: points (m, float3), normals (-, vertex),
                         faceVertexCounts (all 3), faceVertexIndices, extent
    particles            Points, purpose guide (viewports, not renders), time-sampled:
                         points (m), widths (m, constant: the
                         particle spacing), primvars:temperature (degC, float),
                         primvars:kind (int, index into customData kind_names),
                         primvars:velocity (m/s, float3); domain walls left out
    solids/<name>        Mesh, static, one per solid object of the scene
    ground               Mesh, static: a large square at render.ground.height
    camera               Camera from render.camera (vertical aperture 24 mm)
    sun, sky             DistantLight (normalized: intensity = render.sun.intensity,
                         an irradiance) and DomeLight (a lat-long texture, sky.hdr for
                         the procedural sky, its pole turned onto z) from render
    materials/<name>     UsdPreviewSurface: ice and water transmissive with their IOR,
                         solid and ground opaque

The layer is saved after every frame (crate files append, so a save costs about the
frame's size), so a run that stops leaves a stage holding every frame written.
Reopening it with ``resume_frame`` drops the samples after that frame and appends.
``pxr`` (pip package ``usd-core``) is imported only when a stage is made.
"""
from __future__ import annotations

import errno
import logging
import re
from pathlib import Path
from typing import Dict, Iterable, Mapping, Optional, Sequence, Tuple

import numpy as np

from icemelt.export.errors import ExportError
from icemelt.core.state import KIND_NAMES
from icemelt.render.pathtracer.camera import camera_frame
from icemelt.render.pathtracer.sky import procedural_sky
import trimesh

log = logging.getLogger(__name__)

USD_FILE = "run.usdc"
SKY_FILE = "sky.hdr"
#: Vertical film size of the USD camera in tenths of a stage unit, as UsdGeom.Camera
#: measures apertures and focal lengths: 0.24 = 24 mm at metersPerUnit 1 (the Super 35
#: height). The focal length follows from render.camera.fov.
APERTURE_V = 0.24
#: Half the side of the ground square, in domain diagonals: far enough that its edge
#: sits on the horizon, as the path tracer's infinite plane does.
GROUND_EXTENT = 1000.0


def import_pxr():
    """The ``pxr`` modules (Usd, UsdGeom, UsdLux, UsdShade, Sdf, Gf, Vt); ExportError
    naming the pip extra when ``usd-core`` is not installed."""
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdShade, Vt  # optional: the usd extra
    except ImportError:
        raise ExportError("--export usd needs Pixar's USD for Python: "
                          "pip install 'icemelt[usd]' (package usd-core)") from None
    return Usd, UsdGeom, UsdLux, UsdShade, Sdf, Gf, Vt


def prim_name(text: str) -> str:
    """``text`` as a valid USD prim name (letters, digits, underscores; no leading digit)."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", str(text)) or "_"
    return "_" + name if name[0].isdigit() else name


def write_hdr(path, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) float linear radiance image as a flat Radiance RGBE ``.hdr``."""
    img = np.asarray(rgb, np.float64)
    h, w = img.shape[:2]
    peak = img.max(axis=2)
    mant, expo = np.frexp(peak)
    scale = np.where(peak > 1e-32, mant * 256.0 / np.where(peak > 1e-32, peak, 1.0), 0.0)
    rgbe = np.zeros((h, w, 4), np.uint8)
    rgbe[..., :3] = np.clip(img * scale[..., None], 0, 255).astype(np.uint8)
    rgbe[..., 3] = np.where(peak > 1e-32, expo + 128, 0).astype(np.uint8)
    header = f"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y {h} +X {w}\n".encode("ascii")
    Path(path).write_bytes(header + rgbe.tobytes())
    return Path(path)


def _look_at_matrix(Gf, eye, right, up, back):
    """Row-vector transform whose local x, y, z axes are right, up, back, at ``eye``."""
    rows = [list(map(float, right)) + [0.0], list(map(float, up)) + [0.0],
            list(map(float, back)) + [0.0], list(map(float, eye)) + [1.0]]
    return Gf.Matrix4d(rows)


def _frame_from_z(z):
    """Unit x, y completing unit ``z`` to a right-handed frame."""
    z = np.asarray(z, np.float64) / np.linalg.norm(z)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return x, np.cross(z, x), z


class UsdStageWriter:
    """Writes ``root/run.usdc``: the static prims once, then :meth:`write_frame` per
    output frame. ``solids``: (name, trimesh.Trimesh in world coordinates, m) per solid
    object. ``resume_frame``: reopen the existing stage and keep samples up to it."""

    def __init__(self, root, loaded, solids: Sequence[Tuple[str, object]] = (), *,
                 resume_frame: Optional[int] = None):
        (self.Usd, self.UsdGeom, self.UsdLux, self.UsdShade, self.Sdf, self.Gf,
         self.Vt) = import_pxr()
        self.root = Path(root)
        self.path = self.root / USD_FILE
        self.loaded = loaded
        self.scene = loaded.scene
        self.base = "/" + prim_name(loaded.name)
        self.root.mkdir(parents=True, exist_ok=True)
        if resume_frame is not None and self.path.is_file():
            self.stage = self.Usd.Stage.Open(str(self.path))
            self._drop_after(int(resume_frame))
        else:
            if self.path.exists():
                self.path.unlink()
            self.stage = self.Usd.Stage.CreateNew(str(self.path))
        self.frames = sorted(self._written_frames())
        self._write_static(solids)
        self._set_range()
        self._save()

    def _save(self) -> None:
        """Write the stage to run.usdc; a failure (a full disk, a read-only folder) is
        an OSError naming the file, as for every other file of a run."""
        try:
            ok = self.stage.GetRootLayer().Save()
        except Exception as e:  # pxr raises Tf.ErrorException with USD's message
            raise OSError(errno.EIO, f"USD could not save the stage ({' '.join(str(e).split())[:200]})",
                          str(self.path)) from None
        if not ok:
            raise OSError(errno.EIO, "USD could not save the stage", str(self.path))

    # ------------------------------------------------------------ time codes

    def _written_frames(self) -> Iterable[int]:
        prim = self.stage.GetPrimAtPath(self.base + "/particles")
        if not prim:
            return []
        return [int(round(t)) for t in prim.GetAttribute("points").GetTimeSamples()]

    def _drop_after(self, frame: int) -> None:
        dropped = 0
        for prim in self.stage.Traverse():
            for attr in prim.GetAttributes():
                for t in attr.GetTimeSamples():
                    if t > frame + 1e-6:
                        attr.ClearAtTime(t)
                        dropped += 1
        if dropped:
            log.info("dropped %d USD time samples after frame %d in %s", dropped, frame, self.path)

    def _set_range(self) -> None:
        fps = float(self.scene.time.fps)
        self.stage.SetTimeCodesPerSecond(fps)
        self.stage.SetFramesPerSecond(fps)
        first = self.frames[0] if self.frames else 0
        last = self.frames[-1] if self.frames else 0
        self.stage.SetStartTimeCode(first)
        self.stage.SetEndTimeCode(last)

    # ---------------------------------------------------------------- static

    def _write_static(self, solids) -> None:
        UsdGeom = self.UsdGeom
        stage = self.stage
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        root = UsdGeom.Xform.Define(stage, self.base)
        stage.SetDefaultPrim(root.GetPrim())
        stage.GetRootLayer().customLayerData = {"creator": "icemelt", "scene": self.loaded.name}
        mats = self._materials()
        for kind in ("ice", "water"):
            mesh = UsdGeom.Mesh.Define(stage, f"{self.base}/{kind}")
            mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
            self._bind(mesh, mats[kind])
        pts = UsdGeom.Points.Define(stage, f"{self.base}/particles")
        # A guide: shown in viewports and imported on request, never rendered (the air
        # particles fill the whole domain).
        pts.CreatePurposeAttr(UsdGeom.Tokens.guide)
        pts.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        pts.CreateWidthsAttr(self.Vt.FloatArray([float(self.scene.spacing)]))
        pts.GetPrim().SetCustomDataByKey("kind_names", self._kind_names())
        api = UsdGeom.PrimvarsAPI(pts)
        sdf = self.Sdf.ValueTypeNames
        for name, typ in (("temperature", sdf.FloatArray), ("kind", sdf.IntArray),
                          ("velocity", sdf.Vector3fArray)):
            api.CreatePrimvar(name, typ, UsdGeom.Tokens.vertex)
        UsdGeom.Scope.Define(stage, f"{self.base}/solids")
        for name, tm in solids:
            mesh = UsdGeom.Mesh.Define(stage, f"{self.base}/solids/{prim_name(name)}")
            self._set_mesh(mesh, tm, self.Usd.TimeCode.Default())
            self._bind(mesh, mats["solid"])
        ground = self.scene.render.ground
        if ground.enabled:
            mesh = UsdGeom.Mesh.Define(stage, f"{self.base}/ground")
            self._set_mesh(mesh, self._ground_mesh(), self.Usd.TimeCode.Default())
            self._bind(mesh, mats["ground"])
        self._camera()
        self._lights()

    def _kind_names(self):

        return self.Vt.StringArray(list(KIND_NAMES))

    def _ground_mesh(self):

        lo = np.asarray(self.scene.domain.lo, np.float64)
        hi = np.asarray(self.scene.domain.hi, np.float64)
        g = self.scene.render.ground
        z = float(lo[2] if g.height is None else g.height)
        c = 0.5 * (lo + hi)
        r = GROUND_EXTENT * float(np.linalg.norm(hi - lo))
        v = [[c[0] - r, c[1] - r, z], [c[0] + r, c[1] - r, z],
             [c[0] + r, c[1] + r, z], [c[0] - r, c[1] + r, z]]
        return trimesh.Trimesh(vertices=v, faces=[[0, 1, 2], [0, 2, 3]], process=False)

    def _materials(self) -> Dict[str, object]:
        UsdShade, sdf = self.UsdShade, self.Sdf.ValueTypeNames
        m = self.scene.render.materials
        g = self.scene.render.ground
        # Dielectrics: the colour is what 5 cm of the medium lets through, so the
        # preview tints like our path tracer's Beer-Lambert absorption.
        looks = {
            "ice": dict(diffuseColor=tuple(np.exp(-np.asarray(m.ice.absorption) * 0.05)),
                        roughness=0.05, opacity=0.1, ior=m.ice.ior),
            "water": dict(diffuseColor=tuple(np.exp(-np.asarray(m.water.absorption) * 0.05)),
                          roughness=0.02, opacity=0.1, ior=m.water.ior),
            "solid": dict(diffuseColor=tuple(m.solid.diffuse), roughness=m.solid.roughness,
                          opacity=1.0, ior=1.5),
            "ground": dict(diffuseColor=tuple(g.albedo), roughness=g.roughness, opacity=1.0,
                           ior=1.5),
        }
        self.UsdGeom.Scope.Define(self.stage, f"{self.base}/materials")
        out = {}
        for name, look in looks.items():
            path = f"{self.base}/materials/{name}"
            mat = UsdShade.Material.Define(self.stage, path)
            sh = UsdShade.Shader.Define(self.stage, path + "/preview")
            sh.CreateIdAttr("UsdPreviewSurface")
            sh.CreateInput("diffuseColor", sdf.Color3f).Set(self.Gf.Vec3f(*map(float, look["diffuseColor"])))
            for key in ("roughness", "opacity", "ior"):
                sh.CreateInput(key, sdf.Float).Set(float(look[key]))
            sh.CreateInput("metallic", sdf.Float).Set(0.0)
            mat.CreateSurfaceOutput().ConnectToSource(sh.ConnectableAPI(), "surface")
            out[name] = mat
        return out

    def _bind(self, gprim, material) -> None:
        prim = gprim.GetPrim()
        self.UsdShade.MaterialBindingAPI.Apply(prim).Bind(material)

    def _camera(self) -> None:

        r = self.scene.render
        cf = camera_frame(r.camera, r.resolution, self.scene.domain.lo, self.scene.domain.hi)
        cam = self.UsdGeom.Camera.Define(self.stage, f"{self.base}/camera")
        xf = self.UsdGeom.Xformable(cam)
        xf.ClearXformOpOrder()
        xf.AddTransformOp().Set(_look_at_matrix(self.Gf, cf.eye, cf.right, cf.up, -cf.forward))
        focal = 0.5 * APERTURE_V / cf.tan_half
        cam.CreateProjectionAttr(self.UsdGeom.Tokens.perspective)
        cam.CreateVerticalApertureAttr(APERTURE_V)
        cam.CreateHorizontalApertureAttr(APERTURE_V * cf.aspect)
        cam.CreateFocalLengthAttr(focal)
        cam.CreateClippingRangeAttr(self.Gf.Vec2f(0.01, 1000.0))
        cam.CreateFocusDistanceAttr(float(cf.focus))
        if cf.lens_radius > 0:  # f-number = focal length / lens diameter (both m)
            cam.CreateFStopAttr(float(0.1 * focal / (2.0 * cf.lens_radius)))

    def _lights(self) -> None:
        UsdLux, Gf = self.UsdLux, self.Gf
        r = self.scene.render
        sun = UsdLux.DistantLight.Define(self.stage, f"{self.base}/sun")
        x, y, z = _frame_from_z(r.sun.direction)  # the light shines along its -z
        xf = self.UsdGeom.Xformable(sun)
        xf.ClearXformOpOrder()
        xf.AddTransformOp().Set(_look_at_matrix(Gf, (0, 0, 0), x, y, z))
        sun.CreateAngleAttr(float(r.sun.angular_size))
        # normalize: intensity is the irradiance on a plane facing the light, whatever
        # its angle, as render.sun.intensity is.
        sun.CreateNormalizeAttr(True)
        sun.CreateIntensityAttr(float(r.sun.intensity))
        sun.CreateColorAttr(Gf.Vec3f(*map(float, r.sun.color)))
        dome = UsdLux.DomeLight.Define(self.stage, f"{self.base}/sky")
        sky = r.sky
        if sky.type == "uniform":
            dome.CreateColorAttr(Gf.Vec3f(*map(float, sky.color)))
            dome.CreateIntensityAttr(float(sky.intensity))
            return
        if sky.type == "procedural":

            tex = write_hdr(self.root / SKY_FILE, procedural_sky(sky))
            dome.CreateTextureFileAttr(self.Sdf.AssetPath("./" + tex.name))
            dome.CreateIntensityAttr(1.0)
        else:
            dome.CreateTextureFileAttr(self.Sdf.AssetPath(str(self.loaded.resolve(sky.path))))
            dome.CreateIntensityAttr(float(sky.intensity))
        dome.CreateTextureFormatAttr(UsdLux.Tokens.latlong)
        # A lat-long dome has its pole on its local y axis: turn it onto z.
        xf = self.UsdGeom.Xformable(dome)
        xf.ClearXformOpOrder()
        xf.AddRotateXYZOp().Set(Gf.Vec3f(90.0, 0.0, float(sky.rotation)))

    # ---------------------------------------------------------------- frames

    def _set_mesh(self, mesh, tm, t) -> None:
        Vt = self.Vt
        v = np.ascontiguousarray(np.asarray(tm.vertices, np.float32).reshape(-1, 3))
        f = np.ascontiguousarray(np.asarray(tm.faces, np.int32).reshape(-1, 3))
        n = np.ascontiguousarray(np.asarray(tm.vertex_normals, np.float32).reshape(-1, 3)) \
            if len(v) else np.zeros((0, 3), np.float32)
        mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(v), t)
        mesh.GetNormalsAttr().Set(Vt.Vec3fArray.FromNumpy(n), t)
        mesh.GetFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(len(f), 3, np.int32)), t)
        mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(f.reshape(-1)), t)
        lo_hi = [v.min(0), v.max(0)] if len(v) else [np.zeros(3), np.zeros(3)]
        mesh.GetExtentAttr().Set(Vt.Vec3fArray([self.Gf.Vec3f(*map(float, e)) for e in lo_hi]), t)
        mesh.CreateSubdivisionSchemeAttr(self.UsdGeom.Tokens.none)

    def write_frame(self, frame: int, arrays: Mapping[str, np.ndarray],
                    surfaces: Mapping[str, object]) -> Path:
        """Add time code ``frame``: the surfaces {"ice", "water": trimesh.Trimesh (m)}
        and the particles (``arrays`` as from ``Particles.to_numpy()`` or a frame npz:
        x (N, 3) m, v (N, 3) m/s, T (N,) degC, kind (N,), obj (N,)); then save."""
        Vt = self.Vt
        t = self.Usd.TimeCode(float(frame))
        for kind in ("ice", "water"):
            mesh = self.UsdGeom.Mesh.Get(self.stage, f"{self.base}/{kind}")
            self._set_mesh(mesh, surfaces[kind], t)
        keep = np.asarray(arrays["obj"]) >= 0
        x = np.ascontiguousarray(np.asarray(arrays["x"], np.float32).reshape(-1, 3)[keep])
        v = np.ascontiguousarray(np.asarray(arrays["v"], np.float32).reshape(-1, 3)[keep])
        pts = self.UsdGeom.Points.Get(self.stage, f"{self.base}/particles")
        pts.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(x), t)
        lo_hi = [x.min(0), x.max(0)] if len(x) else [np.zeros(3), np.zeros(3)]
        pts.GetExtentAttr().Set(Vt.Vec3fArray([self.Gf.Vec3f(*map(float, e)) for e in lo_hi]), t)
        api = self.UsdGeom.PrimvarsAPI(pts)
        api.GetPrimvar("temperature").Set(
            Vt.FloatArray.FromNumpy(np.ascontiguousarray(np.asarray(arrays["T"], np.float32)[keep])), t)
        api.GetPrimvar("kind").Set(
            Vt.IntArray.FromNumpy(np.ascontiguousarray(np.asarray(arrays["kind"], np.int32)[keep])), t)
        api.GetPrimvar("velocity").Set(Vt.Vec3fArray.FromNumpy(v), t)
        if int(frame) not in self.frames:
            self.frames = sorted(self.frames + [int(frame)])
        self._set_range()
        self._save()
        return self.path

