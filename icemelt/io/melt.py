"""Where the ice of a run has melted, from its particle files (docs/validation.md).

An ice particle's melted fraction is its specific enthalpy over the model's latent heat,
clipped to 0 .. 1 (the phase model, :class:`icemelt.core.phase.PhaseModel`: h runs from 0
to L while it melts);
a particle that has turned to water has melted whole. Particle files keep no particle
identity (the neighbour sort reorders them), so a region's melted fraction is taken
from where the ice is now: 1 - (unmelted ice in the region) / (ice in it at frame 0),
which holds while the ice has not moved (check the body positions in log.jsonl).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Dict, Optional

import numpy as np

from icemelt.io.run_dir import PARTICLES_DIR, SCENE_FILE, RunDirError, read_scene_data
from icemelt.core.phase import PhaseModel
from icemelt.core.state import KIND_ICE


def model_phase(run_root) -> PhaseModel:
    """The phase model of the run's scene.yaml (its latent heat over heat.melt_speedup)."""
    data = read_scene_data(run_root)
    try:
        return PhaseModel.of_heat_data(data["heat"])
    except (KeyError, TypeError, ValueError) as e:
        raise RunDirError(f"{Path(run_root) / SCENE_FILE}: no heat.latent_heat to measure "
                          f"melting with ({type(e).__name__})") from None


def unmelted(frame: Dict[str, np.ndarray], phase: PhaseModel, obj: Optional[int] = None) -> tuple:
    """(positions (M, 3) m, unmelted fraction (M,)) of the ice particles of a frame's
    arrays (as in particles/NNNNN.npz), of scene object ``obj`` only when given."""
    sel = np.asarray(frame["kind"]) == KIND_ICE
    if obj is not None:
        sel &= np.asarray(frame["obj"]) == obj
    return np.asarray(frame["x"], np.float64)[sel], phase.unmelted_np(np.asarray(frame["h"])[sel])


def melted_by_region(first: Dict[str, np.ndarray], now: Dict[str, np.ndarray], phase: PhaseModel,
                     regions: Dict[str, Callable[[np.ndarray], np.ndarray]],
                     obj: Optional[int] = None) -> Dict[str, float]:
    """Melted fraction (-) of each region (a function of positions (N, 3) giving a bool
    mask) between the frames ``first`` (the initial ice) and ``now``."""
    x0, _ = unmelted(first, phase, obj)
    x1, left = unmelted(now, phase, obj)
    out = {}
    for name, inside in regions.items():
        n0 = int(np.count_nonzero(inside(x0)))
        out[name] = float(1.0 - left[inside(x1)].sum() / n0) if n0 else float("nan")
    return out


def melted_halves(run_root, frame: int, axis: int = 0, at: Optional[float] = None,
                  obj: Optional[int] = None) -> Dict[str, float]:
    """Melted fraction of the ice on either side of the plane ``x[axis] = at`` (default
    the initial ice's centre) at ``frame``: {"low": ..., "high": ..., "at": at}. In the
    default scene the heater stands on the high-x side."""
    root = Path(run_root)
    files = sorted((root / PARTICLES_DIR).glob("*.npz"))
    if not files:
        raise RunDirError(f"{str(run_root)!r}: no particles/NNNNN.npz to measure melting in")
    first = dict(np.load(files[0]))
    now_path = root / PARTICLES_DIR / f"{int(frame):05d}.npz"
    if not now_path.is_file():
        raise RunDirError(f"{str(run_root)!r}: no particle file for frame {frame}")
    now = dict(np.load(now_path))
    phase = model_phase(root)
    if at is None:
        at = float(unmelted(first, phase, obj)[0][:, axis].mean())
    res = melted_by_region(first, now, phase, {"low": lambda x: x[:, axis] < at,
                                                "high": lambda x: x[:, axis] >= at}, obj)
    res["at"] = at
    return res
