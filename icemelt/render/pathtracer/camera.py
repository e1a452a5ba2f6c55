"""Camera: from ``scene.render.camera`` to primary rays (pinhole or thin lens).

Image convention: pixel (row y, column x), row 0 at the top, x to the right; the
film spans the vertical field of view ``fov`` and the aspect ratio of the
resolution. With ``aperture > 0`` rays start on a lens disc of that diameter and
meet at the plane ``focus_distance`` in front of the eye (thin-lens model).
"""
import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np
import taichi as ti

from icemelt.render.pathtracer.sampling import concentric_disk

#: Direction from the scene centre towards the default eye (from -y, raised).
DEFAULT_VIEW_DIR = np.array([0.3, -1.0, 0.55])


@dataclass(frozen=True)
class CameraFrame:
    """A placed camera: eye (m), unit right/up/forward, film and lens sizes.

    ``tan_half`` is tan(fov/2), ``aspect`` width/height, ``lens_radius`` (m) and
    ``focus`` (m, distance of the sharp plane along forward).
    """

    eye: np.ndarray
    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    tan_half: float
    aspect: float
    lens_radius: float
    focus: float
    fov: float

    def kernel_args(self) -> Tuple[ti.math.vec3, ti.math.mat3, ti.math.vec4]:
        """(eye, basis with columns right, up, forward, (tan_half*aspect, tan_half,
        lens_radius, focus)) as passed to the trace kernel."""
        basis = np.stack([self.right, self.up, self.forward], axis=1)
        return (ti.math.vec3(*self.eye), ti.math.mat3(basis),
                ti.math.vec4(self.tan_half * self.aspect, self.tan_half, self.lens_radius,
                             self.focus))


def default_view(lo: Sequence[float], hi: Sequence[float], fov_deg: float,
                 aspect: float) -> Tuple[np.ndarray, np.ndarray]:
    """(eye, look_at) that frames the box [lo, hi] (m) whole, seen along DEFAULT_VIEW_DIR."""
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    half_v = math.radians(fov_deg) / 2
    half_h = math.atan(math.tan(half_v) * aspect)
    dist = 1.05 * radius / math.sin(min(half_v, half_h))
    view = DEFAULT_VIEW_DIR / np.linalg.norm(DEFAULT_VIEW_DIR)
    return centre + dist * view, centre


def camera_frame(camera, resolution: Sequence[int], lo: Optional[Sequence[float]] = None,
                 hi: Optional[Sequence[float]] = None) -> CameraFrame:
    """Place ``camera`` (:class:`icemelt.scene.render_schema.Camera`) for an image of
    ``resolution`` = (width, height) pixels. ``lo``/``hi`` (m) is the box framed when
    the camera has no position or look_at (default: the unit cube)."""
    w, h = int(resolution[0]), int(resolution[1])
    aspect = w / h
    lo = (0.0, 0.0, 0.0) if lo is None else lo
    hi = (1.0, 1.0, 1.0) if hi is None else hi
    eye0, target0 = default_view(lo, hi, camera.fov, aspect)
    target = np.asarray(camera.look_at if camera.look_at is not None else target0, np.float64)
    eye = np.asarray(camera.position if camera.position is not None else eye0, np.float64)
    if camera.position is None and camera.look_at is not None:
        eye = target + (eye0 - target0)
    forward = target - eye
    dist = float(np.linalg.norm(forward))
    if dist == 0:
        raise ValueError("camera position and look_at coincide")
    forward /= dist
    up_hint = np.asarray(camera.up, np.float64)
    right = np.cross(forward, up_hint)
    if np.linalg.norm(right) < 1e-9:
        raise ValueError("camera up is parallel to the view direction")
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    focus = float(camera.focus_distance) if camera.focus_distance is not None else dist
    return CameraFrame(eye=eye, right=right, up=up, forward=forward,
                       tan_half=math.tan(math.radians(camera.fov) / 2), aspect=aspect,
                       lens_radius=0.5 * float(camera.aperture), focus=focus, fov=float(camera.fov))


@ti.func
def primary_ray(eye, basis, film, fx: ti.f32, fy: ti.f32, u1: ti.f32, u2: ti.f32):
    """Ray through film point (fx, fy) in [0, 1]^2 (x right, y down); returns (o, d unit).

    basis: mat3 with columns right, up, forward; film: (tan_half*aspect, tan_half,
    lens_radius, focus); u1, u2: lens sample.
    """
    sx = (2.0 * fx - 1.0) * film.x
    sy = (1.0 - 2.0 * fy) * film.y
    right = ti.Vector([basis[0, 0], basis[1, 0], basis[2, 0]])
    up = ti.Vector([basis[0, 1], basis[1, 1], basis[2, 1]])
    fwd = ti.Vector([basis[0, 2], basis[1, 2], basis[2, 2]])
    d = (fwd + sx * right + sy * up).normalized()
    o = eye
    if film.z > 0.0:
        focus_point = eye + d * (film.w / d.dot(fwd))
        disk = concentric_disk(u1, u2) * film.z
        o = eye + disk.x * right + disk.y * up
        d = (focus_point - o).normalized()
    return o, d
