"""The interactive GGUI viewer of ``icemelt view`` (docs/rendering.md).

Runs a scene's :class:`~icemelt.sim.solver.Simulation` one output frame per drawn frame
and draws it with Taichi GGUI, in a window or offscreen (``show_window=False``, the
same lavapipe route as :mod:`icemelt.render.raster`, on the running Taichi backend).

Mouse: left drag orbits around the target, right drag pans, middle drag (or the
``-`` / ``=`` keys) zooms. Keys (:data:`KEY_HELP`): space pause, n one frame,
r reset, c colour by kind / temperature / speed, m particles / surfaces, e emitters
on/off, arrow keys move the first emitter in the horizontal plane, page up/down
move it vertically. The panel shows simulated time, steps/s, particle counts and
the melted fraction.

Orchestration only: the physics stays in the solver, surfaces come from
:func:`icemelt.surface.surfaces_by_kind`. Colours per kind are those of the raster
previews (:data:`icemelt.render.raster.KIND_COLORS`).
"""
from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import taichi as ti

from icemelt.render.pathtracer.camera import camera_frame
from icemelt.render.raster import AMBIENT, LIGHT
from icemelt.app.view_parts import (COLOR_MODES, KEY_HELP, T_RANGE, _SURFACE_COLORS,
                                    OrbitCamera, display_available, display_problem,
                                    particle_colors, ramp)
from icemelt.core.state import KIND_AIR, KIND_NAMES
from icemelt.app.run import Run
from icemelt.surface import surfaces_by_kind
from icemelt.render.frames import write_png

log = logging.getLogger(__name__)

__all__ = ["COLOR_MODES", "KEY_HELP", "T_RANGE", "OrbitCamera", "Viewer", "display_available",
           "display_problem", "particle_colors", "ramp"]

class Viewer:
    """The viewer of one scene: a Simulation, a GGUI window and the interaction state.

    loaded: a LoadedScene; resolution (w, h) pixels; show_window False draws offscreen.
    Needs a running Taichi (``runtime.init``). The key handlers (:meth:`press`) work
    without a window and are what the window's events call.
    """

    def __init__(self, loaded, resolution: Sequence[int] = (960, 540), show_window: bool = True,
                 particle_radius: Optional[float] = None):

        self.loaded = loaded
        self.scene = loaded.scene
        self.run_loop = Run(loaded)   # the library's run loop, writing nothing
        self.sim = self.run_loop.sim
        self._initial = self.sim.state_dict()
        self._emitters = self.sim.emitters
        self.resolution = (int(resolution[0]), int(resolution[1]))
        self.radius = float(particle_radius or 0.4 * self.scene.spacing)
        self.paused = False
        self.color_mode = COLOR_MODES[0]
        self.surfaces = False
        self.emitters_on = self._emitters is not None
        self.steps_per_s = 0.0
        self.diag = self.sim.diagnostics()
        lo, hi = np.asarray(self.scene.domain.lo), np.asarray(self.scene.domain.hi)
        f = camera_frame(self.scene.render.camera, self.resolution, lo, hi)
        target = f.eye + f.forward * f.focus
        self.camera = OrbitCamera(f.eye, target, f.fov)
        self._extent = float(np.linalg.norm(hi - lo))
        self._cursor = None
        self._window = None
        self._show = bool(show_window)
        self._capacity = 0
        self._x = self._c = None
        self._mesh_fields: Dict[str, Tuple[int, int, object, object, object]] = {}

    # -- interaction (no window needed) --------------------------------------------------
    @property
    def n_emitters(self) -> int:
        return 0 if self._emitters is None else int(self._emitters.n_em)

    def press(self, key: str) -> None:
        """Act on key ``key``: ' ', 'n', 'r', 'c', 'm', 'e', 'Left', 'Right', 'Up', 'Down',
        'Prior' (page up), 'Next' (page down), '-', '='."""
        step = float(self.scene.spacing)  # one particle spacing per key press
        if key == " ":
            self.paused = not self.paused
        elif key == "n":
            self.paused = True
            self.advance()
        elif key == "r":
            self.reset()
        elif key == "c":
            self.color_mode = COLOR_MODES[(COLOR_MODES.index(self.color_mode) + 1) % len(COLOR_MODES)]
        elif key == "m":
            self.surfaces = not self.surfaces
        elif key == "e":
            self.set_emitters(not self.emitters_on)
        elif key in ("Left", "Right", "Up", "Down", "Prior", "Next"):
            d = {"Left": (-step, 0, 0), "Right": (step, 0, 0), "Up": (0, step, 0),
                 "Down": (0, -step, 0), "Prior": (0, 0, step), "Next": (0, 0, -step)}[key]
            self.move_emitter(d)
        elif key == "-":
            self.camera.zoom(1.1)
        elif key == "=":
            self.camera.zoom(1 / 1.1)

    def set_emitters(self, on: bool) -> None:
        """Switch every emitter of the scene on or off (no-op without emitters)."""
        if self._emitters is None:
            return
        self.emitters_on = bool(on)
        self._emitters.set_enabled(on)

    def emitter_position(self) -> Optional[np.ndarray]:
        """Centre of the first emitter's region (m), or None without emitters."""
        if not self.n_emitters:
            return None
        return self._emitters.position(0)

    def move_emitter(self, delta: Sequence[float]) -> None:
        """Shift the first emitter's region by ``delta`` (m)."""
        if not self.n_emitters:
            return
        self._emitters.move(delta, 0)

    def reset(self) -> None:
        """Back to the scene's initial state (emitters back in place, switched on)."""
        self.sim.load_state_dict(self._initial)
        if self._emitters is not None:
            self._emitters.restore()
        self.set_emitters(True)
        self.diag = self.sim.diagnostics()

    def advance(self) -> int:
        """Simulate one output frame; returns its steps (raises SimulationBlowUp)."""
        t0 = time.perf_counter()
        n = self.run_loop.advance()
        self.steps_per_s = n / max(time.perf_counter() - t0, 1e-9)
        self.diag = self.sim.diagnostics()
        return n

    def panel_lines(self) -> List[str]:
        """The text of the on-screen panel."""
        counts = self.diag["counts"]
        lines = [f"t = {self.sim.time:.4f} s   frame {self.sim.frame}",
                 f"{self.steps_per_s:.0f} steps/s" + ("   (paused)" if self.paused else ""),
                 "  ".join(f"{k} {counts.get(k, 0)}" for k in KIND_NAMES),
                 f"melted {100 * self.diag['melted_fraction']:.1f} %",
                 f"colour: {self.color_mode}   {'surfaces' if self.surfaces else 'particles'}"
                 f"   emitters {'on' if self.emitters_on else 'off'}" if self.n_emitters else
                 f"colour: {self.color_mode}   {'surfaces' if self.surfaces else 'particles'}"]
        return lines

    # -- drawing -------------------------------------------------------------------------
    def _open(self):
        if self._window is None:
            self._window = ti.ui.Window(f"icemelt view: {self.loaded.name}", self.resolution,
                                        show_window=self._show, vsync=self._show)
            self._canvas = self._window.get_canvas()
            self._scene3d = self._window.get_scene()
            self._ti_camera = ti.ui.Camera()
        return self._window

    def _ensure(self, n: int) -> None:
        if n > self._capacity:
            self._capacity = max(n, int(self._capacity * 1.5) + 1, 1024)
            self._x = ti.Vector.field(3, ti.f32, self._capacity)
            self._c = ti.Vector.field(3, ti.f32, self._capacity)

    def _mesh_field(self, name: str, nv: int, ni: int):
        cap_v, cap_i, v, nrm, idx = self._mesh_fields.get(name, (0, 0, None, None, None))
        if nv > cap_v or ni > cap_i:
            cap_v, cap_i = max(nv, int(cap_v * 1.5) + 3), max(ni, int(cap_i * 1.5) + 3)
            v = ti.Vector.field(3, ti.f32, cap_v)
            nrm = ti.Vector.field(3, ti.f32, cap_v)
            idx = ti.field(ti.i32, cap_i)
            self._mesh_fields[name] = (cap_v, cap_i, v, nrm, idx)
        return cap_v, cap_i, v, nrm, idx

    def _draw_particles(self, arrays) -> None:
        kind, obj = np.asarray(arrays["kind"]), np.asarray(arrays["obj"])
        keep = (obj >= 0) & (kind != KIND_AIR)
        if self.color_mode != "kind":
            keep = obj >= 0  # air shows the heat and the flow
        x = np.asarray(arrays["x"], np.float32)[keep]
        col = particle_colors(self.color_mode, kind[keep], np.asarray(arrays["T"])[keep],
                              np.asarray(arrays["v"])[keep])
        n = len(x)
        if n == 0:
            return
        self._ensure(n)
        pad = np.zeros((self._capacity, 3), np.float32)
        pad[:n] = x
        self._x.from_numpy(pad)
        pad[:n] = col
        self._c.from_numpy(pad)
        self._scene3d.particles(self._x, radius=self.radius, per_vertex_color=self._c, index_count=n)

    def _draw_surfaces(self, arrays) -> None:

        meshes = surfaces_by_kind(arrays, self.scene.spacing, self.scene.surface.grid_spacing,
                                  kinds=tuple(_SURFACE_COLORS))
        for name, mesh in meshes.items():
            nv, ni = len(mesh.vertices), 3 * len(mesh.faces)
            if nv == 0 or ni == 0:
                continue
            cap_v, cap_i, v, nrm, idx = self._mesh_field(name, nv, ni)
            pv = np.zeros((cap_v, 3), np.float32)
            pv[:nv] = mesh.vertices
            v.from_numpy(pv)
            pv[:nv] = mesh.vertex_normals
            nrm.from_numpy(pv)
            pi = np.zeros(cap_i, np.int32)
            pi[:ni] = np.asarray(mesh.faces, np.int32).reshape(-1)
            idx.from_numpy(pi)
            self._scene3d.mesh(v, indices=idx, normals=nrm, color=_SURFACE_COLORS[name],
                               two_sided=True, vertex_count=nv, index_count=ni)

    def draw(self) -> None:
        """Draw the current state into the window (and its panel)."""
        window = self._open()
        cam = self._ti_camera
        cam.position(*self.camera.eye)
        cam.lookat(*self.camera.target)
        cam.up(0.0, 0.0, 1.0)
        cam.fov(self.camera.fov)
        cam.z_near(max(1e-4, 1e-3 * self._extent))
        cam.z_far(1e3 * max(self._extent, 1.0))
        self._canvas.set_background_color((0.1, 0.1, 0.12))
        s = self._scene3d
        s.set_camera(cam)
        s.ambient_light((AMBIENT,) * 3)
        s.point_light(pos=tuple(self.camera.eye + 0.5 * self._extent * np.array([0, 0, 1.0])),
                      color=(LIGHT,) * 3)
        arrays = self.sim.particles.to_numpy()
        if self.surfaces:
            self._draw_surfaces(arrays)
        else:
            self._draw_particles(arrays)
        self._canvas.scene(s)
        gui = window.get_gui()
        with gui.sub_window("icemelt", 0.01, 0.01, 0.42, 0.24):
            for line in self.panel_lines():
                gui.text(line)
            gui.text(KEY_HELP if self._show else "offscreen")

    def image(self) -> np.ndarray:
        """(h, w, 3) uint8 sRGB picture of the last :meth:`draw`."""
        buf = self._window.get_image_buffer_as_numpy()  # (w, h, 4), row 0 at the bottom
        rgb = np.transpose(buf[:, ::-1, :3], (1, 0, 2))
        if rgb.dtype != np.uint8:
            rgb = np.round(np.clip(rgb, 0.0, 1.0) * 255.0).astype(np.uint8)
        return np.ascontiguousarray(rgb)

    _KEYS = {ti.ui.SPACE: " ", ti.ui.LEFT: "Left", ti.ui.RIGHT: "Right", ti.ui.UP: "Up",
             ti.ui.DOWN: "Down"}

    def _handle_input(self) -> None:
        window = self._window
        for e in window.get_events(ti.ui.PRESS):
            key = self._KEYS.get(e.key, e.key)
            if key == ti.ui.ESCAPE:
                window.running = False
            elif isinstance(key, str):
                self.press(key)
        cur = np.asarray(window.get_cursor_pos(), np.float64)
        if self._cursor is not None:
            dx, dy = cur - self._cursor
            if window.is_pressed(ti.ui.LMB):
                self.camera.orbit(dx, dy)
            elif window.is_pressed(ti.ui.RMB):
                self.camera.pan(dx, dy)
            elif window.is_pressed(ti.ui.MMB):
                self.camera.zoom(math.exp(-2.0 * dy))
        self._cursor = cur

    def run(self) -> None:
        """The interactive loop, until the window is closed (Esc or the close button)."""
        window = self._open()
        while window.running:
            self._handle_input()
            if not self.paused:
                self.advance()
            self.draw()
            window.show()

    def run_offscreen(self, frames: int, out_dir) -> List[Path]:
        """Draw frame 0 and ``frames`` simulated frames offscreen into
        ``out_dir/view_NNNNN.png`` (NNNNN = simulation frame); returns the files."""

        out = Path(out_dir)
        written = []
        for i in range(int(frames) + 1):
            if i:
                self.advance()
            self.draw()
            written.append(write_png(out / f"view_{self.sim.frame:05d}.png", self.image()))
        return written

    def close(self) -> None:
        if self._window is not None:
            self._window.destroy()
            self._window = None
