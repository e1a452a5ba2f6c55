"""Quick previews: particles drawn as shaded spheres by Taichi GGUI, offscreen.

GGUI renders through Vulkan; on a machine without a GPU Mesa's lavapipe driver
(Debian package ``mesa-vulkan-drivers``) provides one, and the window is never
shown (``show_window=False``), so no display is needed. It works with Taichi on
the CPU backend as well as on GPU backends. :func:`vulkan_available` tells, in a
subprocess, whether a window can be made here.

Colours by kind (sRGB, before GGUI's lighting): :data:`KIND_COLORS`. Air particles
and domain walls are not drawn (they would hide everything else).
"""
import logging
import subprocess
import sys
from typing import Dict, Optional, Sequence, Tuple

import numpy as np
import taichi as ti

from icemelt.render.pathtracer.camera import camera_frame
from icemelt.core.state import KIND_ICE, KIND_SOLID, KIND_WATER

log = logging.getLogger(__name__)

#: Base colour of each drawn kind (-, RGB in [0, 1]).
KIND_COLORS: Dict[int, Tuple[float, float, float]] = {
    KIND_WATER: (0.10, 0.35, 0.95),
    KIND_ICE: (0.80, 0.95, 1.00),
    KIND_SOLID: (0.60, 0.45, 0.30),
}
AMBIENT = 0.45
LIGHT = 0.75

_PROBE = ("import taichi as ti; from icemelt import runtime; runtime.init('cpu'); "
          "w = ti.ui.Window('probe', (8, 8), show_window=False); "
          "w.get_canvas().set_background_color((0, 0, 0)); "
          "print(w.get_image_buffer_as_numpy().shape)")


def vulkan_available(timeout: float = 120.0) -> Tuple[bool, str]:
    """(True, "") if a GGUI offscreen window works in a fresh process, else (False, why).

    Run in a subprocess because a missing Vulkan driver can abort the process."""
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                           timeout=timeout)
    except (OSError, subprocess.TimeoutExpired) as err:
        return False, f"GGUI probe failed: {err}"
    if r.returncode != 0:
        return False, (f"no Vulkan device for GGUI ({_last_error(r.stderr or r.stdout)}); "
                       f"{VULKAN_HINT}")
    return True, ""


#: How to get a Vulkan device where there is none.
VULKAN_HINT = ("install a Vulkan driver: the GPU's own, or Mesa's software one on any CPU "
               "(Debian/Ubuntu: apt install mesa-vulkan-drivers)")


def _last_error(text: str) -> str:
    """The exception line of a child's traceback ("RuntimeError: ..."), else its last
    line, on one line."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    for line in reversed(lines):
        head = line.split(":", 1)[0]
        if head.endswith(("Error", "Exception")) and " " not in head:
            return line[:200]
    return lines[-1][:200] if lines else "no output"


class Rasterizer:
    """An offscreen GGUI window of ``resolution`` (w, h) pixels drawing particle sets.

    camera: :class:`~icemelt.scene.render_schema.Camera` (placed as for the path
    tracer, framed on ``bounds`` when it has no position); particle_radius (m);
    background: sRGB colour. Needs a running Taichi.
    """

    def __init__(self, resolution: Sequence[int], camera, bounds, particle_radius: float,
                 background=(0.1, 0.1, 0.12)):
        self.resolution = (int(resolution[0]), int(resolution[1]))
        self.frame = camera_frame(camera, self.resolution, bounds[0], bounds[1])
        self.radius = float(particle_radius)
        self.background = tuple(float(c) for c in background)
        self._window = ti.ui.Window("icemelt preview", self.resolution, show_window=False)
        self._canvas = self._window.get_canvas()
        self._scene = self._window.get_scene()
        self._camera = ti.ui.Camera()
        f = self.frame
        target = f.eye + f.forward
        self._camera.position(*f.eye)
        self._camera.lookat(*target)
        self._camera.up(*f.up)
        self._camera.fov(f.fov)
        dist = float(np.linalg.norm(np.asarray(bounds[1]) - np.asarray(bounds[0])))
        self._camera.z_near(max(1e-4, 1e-3 * dist))
        self._camera.z_far(1e3 * max(dist, 1.0))
        self._light = tuple(f.eye + 0.5 * dist * (f.up - f.right))
        self._capacity = 0
        self._x = None
        self._color = None

    def _ensure(self, n: int) -> None:
        if n <= self._capacity:
            return
        cap = max(n, int(self._capacity * 1.5) + 1, 1024)
        self._x = ti.Vector.field(3, ti.f32, cap)
        self._color = ti.Vector.field(3, ti.f32, cap)
        self._capacity = cap

    def render(self, x: np.ndarray, kind: np.ndarray, obj: Optional[np.ndarray] = None) -> np.ndarray:
        """(h, w, 3) uint8 sRGB picture of particles ``x`` (N, 3) m with ``kind`` (N,)
        KIND_*; ``obj`` (N,) drops domain walls (-1) when given."""
        x = np.asarray(x, np.float32).reshape(-1, 3)
        kind = np.asarray(kind).reshape(-1)
        keep = np.isin(kind, list(KIND_COLORS))
        if obj is not None:
            keep &= np.asarray(obj).reshape(-1) >= 0
        x, kind = x[keep], kind[keep]
        n = int(x.shape[0])
        lut = np.zeros((max(KIND_COLORS) + 1, 3), np.float32)
        for k, c in KIND_COLORS.items():
            lut[k] = c
        self._canvas.set_background_color(self.background)
        self._scene.set_camera(self._camera)
        self._scene.ambient_light((AMBIENT,) * 3)
        self._scene.point_light(pos=self._light, color=(LIGHT,) * 3)
        if n > 0:
            self._ensure(n)
            pad_x = np.zeros((self._capacity, 3), np.float32)
            pad_c = np.zeros((self._capacity, 3), np.float32)
            pad_x[:n] = x
            pad_c[:n] = lut[kind]
            self._x.from_numpy(pad_x)
            self._color.from_numpy(pad_c)
            self._scene.particles(self._x, radius=self.radius, per_vertex_color=self._color,
                                  index_count=n)
        self._canvas.scene(self._scene)
        buf = self._window.get_image_buffer_as_numpy()  # (w, h, 4), row 0 at the bottom
        rgb = np.transpose(buf[:, ::-1, :3], (1, 0, 2))
        if rgb.dtype != np.uint8:
            rgb = np.round(np.clip(rgb, 0.0, 1.0) * 255.0).astype(np.uint8)
        return np.ascontiguousarray(rgb)

    def close(self) -> None:
        """Release the window (the object cannot render afterwards)."""
        if self._window is not None:
            self._window.destroy()
            self._window = None
