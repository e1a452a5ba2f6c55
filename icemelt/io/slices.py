"""The air's temperature on a plane through the scene, from a run's particle files.

``icemelt plot RUN_DIR`` writes ``RUN_DIR/plots/air_slice_NNNNN.png`` for a few frames:
the particles of ``particles/NNNNN.npz`` whose distance to the plane ``axis = at`` is
at most ``half_width`` (default 0.75 spacing: the lattice layer on the plane, and air
that has moved a little off it) are binned on a square grid of one spacing over the domain's other two axes.
A cell whose particles are mostly air shows their mean temperature (degC, one colour
scale for all frames of a call, with a colour bar, white at the room's temperature, the
median of the air drawn: colder air blue, warmer red); a cell that is mostly ice, solid
or water is drawn in that kind's neutral colour (grey, brown, teal); an empty cell is
pale yellow. The
default plane is ``y`` through the ice's centre in the first particle file, so the
cold air running down the ice and the heater's jet both cross it.
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

import numpy as np

from icemelt.io.run_dir import PARTICLES_DIR, SCENE_FILE, RunDirError, read_scene_data
from icemelt.core.state import KIND_AIR, KIND_ICE, KIND_NAMES
from icemelt.io.plots import DPI, SIZE_PX
from icemelt.io.plots import PLOTS_DIR, _save

log = logging.getLogger(__name__)

AXES = "xyz"
#: Frames drawn when none are asked for: this many, spread evenly over the run.
DEFAULT_SLICES = 4
#: Colours (RGB, 0..1) of the cells that are not air.
KIND_RGB = {"ice": (0.72, 0.72, 0.72), "solid": (0.40, 0.36, 0.33), "water": (0.30, 0.75, 0.75)}
EMPTY_RGB = (1.0, 1.0, 0.85)
#: A diverging map: air colder than the room blue, warmer red, the room's own air white-ish.
COLORMAP = "RdBu_r"
_NPZ = re.compile(r"^(\d{5,})\.npz$")


@dataclass
class AirSlice:
    """One binned slice. ``temperature`` (nv, nu) float64 degC, NaN where the cell is
    not mostly air; ``kind`` (nv, nu) int32 majority kind index (-1 for an empty cell);
    ``u_edges`` (nu + 1,) and ``v_edges`` (nv + 1,) cell edges (m) along the plane's
    axes ``axes`` (indices into x, y, z, horizontal first)."""

    temperature: np.ndarray
    kind: np.ndarray
    u_edges: np.ndarray
    v_edges: np.ndarray
    axes: Tuple[int, int]
    axis: int
    at: float


def plane_axes(axis: int) -> Tuple[int, int]:
    """The two axes of the plane normal to ``axis``: (horizontal, vertical); z is
    vertical for a vertical plane."""
    return {0: (1, 2), 1: (0, 2), 2: (0, 1)}[axis]


def bin_slice(x: np.ndarray, kind: np.ndarray, temperature: np.ndarray, axis: int, at: float,
              spacing: float, lo: Sequence[float], hi: Sequence[float],
              half_width: Optional[float] = None) -> AirSlice:
    """Bin the particles (``x`` (N, 3) m, ``kind`` (N,), ``temperature`` (N,) degC) within
    ``half_width`` (m, default 0.75 spacing, so that air moved off its initial
    layer still counts) of the plane ``x[axis] = at`` on cells of one
    ``spacing`` covering the domain box ``lo`` .. ``hi`` (m)."""
    x = np.asarray(x, np.float64).reshape(-1, 3)
    kind = np.asarray(kind).astype(np.int64).ravel()
    temperature = np.asarray(temperature, np.float64).ravel()
    hw = 0.75 * spacing if half_width is None else float(half_width)
    iu, iv = plane_axes(axis)
    edges = []
    for a in (iu, iv):
        n = max(1, int(np.ceil((hi[a] - lo[a]) / spacing - 1e-9)))
        edges.append(lo[a] + spacing * np.arange(n + 1))
    nu, nv = len(edges[0]) - 1, len(edges[1]) - 1
    near = np.abs(x[:, axis] - at) <= hw
    cu = np.floor((x[near, iu] - lo[iu]) / spacing).astype(np.int64)
    cv = np.floor((x[near, iv] - lo[iv]) / spacing).astype(np.int64)
    inside = (cu >= 0) & (cu < nu) & (cv >= 0) & (cv < nv)
    cell = (cv * nu + cu)[inside]
    k = kind[near][inside]
    t = temperature[near][inside]
    n_kinds = len(KIND_NAMES)
    counts = np.zeros((nv * nu, n_kinds), np.int64)
    np.add.at(counts, (cell, k), 1)
    majority = np.where(counts.sum(axis=1) > 0, np.argmax(counts, axis=1), -1)
    air = k == KIND_AIR
    t_sum = np.bincount(cell[air], weights=t[air], minlength=nv * nu)
    n_air = counts[:, KIND_AIR]
    temp = np.full(nv * nu, np.nan)
    is_air = (majority == KIND_AIR) & (n_air > 0)
    temp[is_air] = t_sum[is_air] / n_air[is_air]
    return AirSlice(temperature=temp.reshape(nv, nu), kind=majority.reshape(nv, nu).astype(np.int32),
                    u_edges=edges[0], v_edges=edges[1], axes=(iu, iv), axis=axis, at=float(at))


def temperature_norm(vmin: float, vmax: float, vcenter: Optional[float] = None):
    """The colour scale: ``vmin`` .. ``vmax`` (degC) onto 0 .. 1, linear on either side of
    ``vcenter`` (at 0.5; default the midpoint, one straight line)."""
    # lazy: importing matplotlib writes ~/.config/matplotlib and, on a fresh
    # machine, builds its font cache; only drawing a plot needs it
    from matplotlib.colors import Normalize, TwoSlopeNorm

    vmax = max(vmax, vmin + 1e-6)
    if vcenter is None or not vmin < vcenter < vmax:
        return Normalize(vmin, vmax, clip=True)
    return TwoSlopeNorm(vcenter, vmin, vmax)


def slice_rgb(s: AirSlice, norm) -> np.ndarray:
    """(nv, nu, 3) float RGB of a slice, row 0 at the bottom: air through COLORMAP with
    ``norm`` (:func:`temperature_norm`), other kinds in KIND_RGB, empty cells grey-white."""
    from matplotlib import colormaps  # lazy (above)

    cmap = colormaps[COLORMAP]
    rgb = np.full(s.kind.shape + (3,), EMPTY_RGB)
    air = ~np.isnan(s.temperature)
    rgb[air] = cmap(np.clip(np.asarray(norm(s.temperature[air])), 0.0, 1.0))[:, :3]
    for name, colour in KIND_RGB.items():
        rgb[s.kind == KIND_NAMES.index(name)] = colour
    return rgb


def slice_figure(s: AirSlice, vmin: float, vmax: float, title: str,
                 vcenter: Optional[float] = None):
    """A matplotlib Figure of the slice (cells as an image in data coordinates, m) with a
    colour bar of the air's temperature (:func:`temperature_norm`); returns (figure, axes)."""
    from matplotlib.cm import ScalarMappable  # lazy (above)
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch


    fig = Figure(figsize=(SIZE_PX[0] / DPI, SIZE_PX[1] / DPI), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    extent = (s.u_edges[0], s.u_edges[-1], s.v_edges[0], s.v_edges[-1])
    norm = temperature_norm(vmin, vmax, vcenter)
    ax.imshow(slice_rgb(s, norm), origin="lower", extent=extent, interpolation="nearest")
    ax.set_aspect("equal")
    ax.set_xlabel(f"{AXES[s.axes[0]]} (m)")
    ax.set_ylabel(f"{AXES[s.axes[1]]} (m)")
    ax.set_title(title)
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=COLORMAP), ax=ax,
                       shrink=0.85)
    bar.set_label("air temperature (degC)")
    ax.legend(handles=[Patch(color=c, label=n) for n, c in KIND_RGB.items()],
              loc="upper left", fontsize="small")
    return fig, ax


def particle_frames(run_root) -> List[int]:
    """Frame numbers of ``run_root/particles/NNNNN.npz``, ascending."""
    folder = Path(run_root) / PARTICLES_DIR
    if not folder.is_dir():
        return []
    return sorted(int(m.group(1)) for p in folder.iterdir() if (m := _NPZ.match(p.name)))


def choose_frames(available: Sequence[int], asked: Optional[Sequence[int]],
                  n: int = DEFAULT_SLICES) -> List[int]:
    """The particle files to draw: for each asked frame the nearest one written (files
    are every output.every frames); without ``asked``, ``n`` spread evenly from the
    first to the last."""
    avail = sorted(set(int(f) for f in available))
    if not avail:
        return []
    if asked is None:
        idx = np.unique(np.round(np.linspace(0, len(avail) - 1, min(n, len(avail)))).astype(int))
        return [avail[i] for i in idx]
    out = []
    for f in asked:
        near = min(avail, key=lambda a: (abs(a - int(f)), a))
        if near not in out:
            out.append(near)
    return out


def _run_geometry(root: Path) -> Tuple[float, np.ndarray, np.ndarray]:
    """(spacing m, domain lo, domain hi) from the run's scene.yaml."""
    data = read_scene_data(root)
    try:
        spacing = float(data["spacing"])
        lo = np.asarray(data["domain"]["lo"], np.float64)
        hi = np.asarray(data["domain"]["hi"], np.float64)
    except (KeyError, TypeError, ValueError) as e:
        raise RunDirError(f"{root / SCENE_FILE}: no spacing and domain to slice on "
                          f"({type(e).__name__}: {str(e)[:120]})") from None
    return spacing, lo, hi


def plot_air_slices(run_root, frames: Optional[Sequence[int]] = None, axis: str = "y",
                    at: Optional[float] = None, out_dir=None) -> List[Path]:
    """Write ``air_slice_NNNNN.png`` (into ``out_dir``, default ``run_root/plots``) for
    ``frames`` (default: DEFAULT_SLICES spread over the run) on the plane ``axis = at``
    (default: through the centre of the ice of the first particle file). Returns the
    files written; none when the run wrote no npz particle files."""

    root = Path(run_root)
    if axis not in AXES:
        raise ValueError(f"slice axis must be one of x, y, z, not {axis!r}")
    a = AXES.index(axis)
    available = particle_frames(root)
    if not available:
        log.info("%s has no particle files (output.export npz); air slices left out", root)
        return []
    spacing, lo, hi = _run_geometry(root)
    chosen = choose_frames(available, frames)
    data = {f: np.load(root / PARTICLES_DIR / f"{f:05d}.npz") for f in chosen}
    if at is None:
        first = np.load(root / PARTICLES_DIR / f"{available[0]:05d}.npz")
        ice = np.asarray(first["kind"]) == KIND_ICE
        pts = np.asarray(first["x"])[ice] if ice.any() else np.asarray(first["x"])
        at = float(pts[:, a].mean()) if len(pts) else 0.5 * float(lo[a] + hi[a])
    slices = {f: bin_slice(d["x"], d["kind"], d["T"], a, at, spacing, lo, hi)
              for f, d in data.items()}
    temps = np.concatenate([s.temperature[~np.isnan(s.temperature)] for s in slices.values()]
                           + [np.zeros(0)])
    vmin, vmax = (float(temps.min()), float(temps.max())) if temps.size else (0.0, 1.0)
    room = float(np.median(temps)) if temps.size else None   # most air is the room's
    out = Path(out_dir) if out_dir is not None else root / PLOTS_DIR
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for f, s in slices.items():
        t = float(data[f]["time"]) if "time" in data[f] else float("nan")
        title = f"{root.name}: air temperature on {axis} = {at:.3f} m, frame {f} (t = {t:.2f} s)"
        fig, _ = slice_figure(s, vmin, vmax, title, vcenter=room)
        written.append(_save(fig, out / f"air_slice_{f:05d}.png"))
    return written
