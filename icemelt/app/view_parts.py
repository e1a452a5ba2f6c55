"""The viewer's parts that need no window: whether a display can be opened (and what is
missing when not), particle colours by kind, temperature or speed, and the orbit camera
(:mod:`icemelt.app.viewer` draws with them)."""
from __future__ import annotations

import math
import os
import sys
from typing import Optional, Sequence

import numpy as np

from icemelt.core.state import KIND_AIR, KIND_ICE, KIND_NAMES, KIND_WATER
from icemelt.render.raster import KIND_COLORS
import socket

COLOR_MODES = ("kind", "temperature", "speed")
KEY_HELP = ("space pause  n step  r reset  c colour  m surfaces  e emitters  "
            "arrows/pgup/pgdn move emitter  mouse: L orbit, R pan, M/-/= zoom")
#: Temperature colour scale (degC): blue at the low end, red at the high end.
T_RANGE = (-10.0, 40.0)
_SURFACE_COLORS = {"ice": KIND_COLORS[KIND_ICE], "water": KIND_COLORS[KIND_WATER]}


def display_available(env=None, platform: str = sys.platform) -> bool:
    """Whether a window can be shown: on Linux and BSD a DISPLAY or WAYLAND_DISPLAY."""
    env = os.environ if env is None else env
    if platform.startswith(("linux", "freebsd", "openbsd")):
        return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))
    return True


def display_problem(env=None, platform: str = sys.platform) -> Optional[str]:
    """Why no window can be shown here (a phrase), or None when one can: on Linux and
    BSD a DISPLAY whose X server accepts a connection (GGUI's windows are X11 ones;
    Wayland sessions provide XWayland)."""
    env = os.environ if env is None else env
    if not platform.startswith(("linux", "freebsd", "openbsd")):
        return None
    display = env.get("DISPLAY", "")
    if not display:
        if env.get("WAYLAND_DISPLAY"):
            return "a Wayland session without XWayland (DISPLAY is not set)"
        return "no display (DISPLAY / WAYLAND_DISPLAY not set)"

    host, _, rest = display.rpartition(":")
    try:
        number = int(rest.split(".")[0])
    except ValueError:
        return f"DISPLAY={display!r} is not an X display name (such as :0)"
    try:
        if host in ("", "unix"):
            path = f"/tmp/.X11-unix/X{number}"
            with socket.socket(socket.AF_UNIX) as sock:
                sock.settimeout(5.0)
                try:
                    sock.connect(path)
                except OSError:  # Linux also has the abstract-namespace socket
                    sock.connect("\0" + path)
        else:
            socket.create_connection((host, 6000 + number), timeout=5.0).close()
    except OSError as e:
        return f"no X server answers at DISPLAY={display} ({e.strerror or e})"
    return None


def ramp(t: np.ndarray) -> np.ndarray:
    """(N, 3) float32 colours of ``t`` in [0, 1] (clipped): blue, cyan, yellow, red."""
    stops = np.array([[0.10, 0.20, 0.90], [0.10, 0.85, 0.90], [0.95, 0.90, 0.15],
                      [0.90, 0.10, 0.10]], np.float32)
    t = np.clip(np.nan_to_num(np.asarray(t, np.float64), nan=0.0), 0.0, 1.0) * (len(stops) - 1)
    i = np.minimum(t.astype(np.int64), len(stops) - 2)
    f = (t - i)[:, None]
    return ((1 - f) * stops[i] + f * stops[i + 1]).astype(np.float32)


def particle_colors(mode: str, kind: np.ndarray, temperature: np.ndarray,
                    v: np.ndarray) -> np.ndarray:
    """(N, 3) colours of particles for colour mode ``mode`` (one of COLOR_MODES):
    kind colours, temperature on :data:`T_RANGE`, or speed relative to the fastest."""
    if mode == "kind":
        lut = np.zeros((len(KIND_NAMES), 3), np.float32)
        for k, c in KIND_COLORS.items():
            lut[k] = c
        lut[KIND_AIR] = (0.85, 0.85, 0.85)
        return lut[np.asarray(kind)]
    if mode == "temperature":
        lo, hi = T_RANGE
        return ramp((np.asarray(temperature, np.float64) - lo) / (hi - lo))
    if mode == "speed":
        speed = np.linalg.norm(np.asarray(v, np.float64), axis=1)
        top = float(speed.max()) if speed.size else 0.0
        return ramp(speed / top if top > 0 else speed)
    raise ValueError(f"unknown colour mode {mode!r}; choose from {', '.join(COLOR_MODES)}")


class OrbitCamera:
    """A camera orbiting ``target`` (m) at ``distance`` (m), by yaw and pitch (rad) about
    the z axis (z up). Pure numbers: no window needed."""

    def __init__(self, eye: Sequence[float], target: Sequence[float], fov: float):
        self.target = np.asarray(target, np.float64)
        d = np.asarray(eye, np.float64) - self.target
        self.distance = float(np.linalg.norm(d)) or 1.0
        self.yaw = math.atan2(d[1], d[0])
        self.pitch = math.asin(max(-1.0, min(1.0, d[2] / self.distance)))
        self.fov = float(fov)

    @property
    def eye(self) -> np.ndarray:
        cp = math.cos(self.pitch)
        return self.target + self.distance * np.array(
            [cp * math.cos(self.yaw), cp * math.sin(self.yaw), math.sin(self.pitch)])

    def orbit(self, dx: float, dy: float) -> None:
        """Turn by a cursor move (dx, dy) in window fractions (a full width = 180 deg)."""
        self.yaw -= math.pi * dx
        self.pitch = max(-1.55, min(1.55, self.pitch - math.pi * dy))

    def pan(self, dx: float, dy: float) -> None:
        """Move the target across the view by a cursor move (window fractions)."""
        fwd = self.target - self.eye
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, (0.0, 0.0, 1.0))
        right /= max(np.linalg.norm(right), 1e-12)
        up = np.cross(right, fwd)
        scale = 2.0 * self.distance * math.tan(math.radians(self.fov) / 2)
        self.target = self.target - scale * (dx * right + dy * up)

    def zoom(self, factor: float) -> None:
        """Scale the distance to the target by ``factor`` (< 1 comes closer)."""
        self.distance = float(min(max(self.distance * factor, 1e-4), 1e4))
