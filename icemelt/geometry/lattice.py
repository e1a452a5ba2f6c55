"""The particle lattice of a scene: points, interior, wall layers, boxes on it.

The lattice point of integer index (i, j, k) sits at lo + s (i + 0.5, j + 0.5, k + 0.5),
lo the domain's lower corner and s the spacing. The interior holds indices
0 .. n_d - 1 per axis with n_d = floor((hi - lo) / s); a domain edge that is not a
whole number of spacings is rounded down (and logged). Walls are ``wall_layers``
lattice layers just outside the interior.
"""
import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)


@dataclass
class Lattice:
    """The scene's particle lattice: origin (m), spacing (m), interior dims."""

    origin: np.ndarray
    spacing: float
    dims: np.ndarray
    wall_layers: int

    def points(self, idx: np.ndarray) -> np.ndarray:
        return (self.origin + self.spacing * (idx.astype(np.float64) + 0.5)).astype(np.float32)

    @property
    def inner_hi(self) -> np.ndarray:
        return self.origin + self.spacing * self.dims

    def inside(self, idx: np.ndarray) -> np.ndarray:
        return np.all((idx >= 0) & (idx < self.dims), axis=1)


def make_lattice(scene, wall_layers: int) -> Lattice:
    lo = np.asarray(scene.domain.lo, dtype=np.float64)
    hi = np.asarray(scene.domain.hi, dtype=np.float64)
    s = float(scene.spacing)
    dims = np.floor((hi - lo) / s + 1e-6).astype(np.int64)
    snapped = lo + dims * s
    if np.any(np.abs(snapped - hi) > 1e-6 * max(1.0, float(np.max(np.abs(hi))))):
        log.info("domain.hi %s rounded down to %s (a whole number of spacings)",
                 tuple(hi), tuple(np.round(snapped, 9)))
    return Lattice(origin=lo, spacing=s, dims=dims, wall_layers=int(wall_layers))


def wall_indices(lat: Lattice) -> np.ndarray:
    """Lattice indices of the wall layers around the interior, (M, 3) int32."""
    w = lat.wall_layers
    d = lat.dims
    out = []
    # slabs: full in x/y for z-walls, then y-walls without z-wall rows, then x-walls
    rng = [np.arange(-w, d[a] + w) for a in range(3)]
    for a in range(3):
        for side in (np.arange(-w, 0), np.arange(d[a], d[a] + w)):
            axes = []
            for b in range(3):
                if b == a:
                    axes.append(side)
                elif b < a:
                    axes.append(np.arange(0, d[b]))  # already covered by the lower-axis walls
                else:
                    axes.append(rng[b])
            g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            out.append(g)
    return np.concatenate(out).astype(np.int32)


def block_indices(lat: Lattice, lo, hi) -> np.ndarray:
    """Interior lattice indices whose points lie in the box [lo, hi)."""
    lo_i = np.ceil((np.asarray(lo) - lat.origin) / lat.spacing - 0.5 - 1e-9).astype(np.int64)
    hi_i = np.ceil((np.asarray(hi) - lat.origin) / lat.spacing - 0.5 - 1e-9).astype(np.int64)
    lo_i = np.maximum(lo_i, 0)
    hi_i = np.minimum(hi_i, lat.dims)
    if np.any(hi_i <= lo_i):
        return np.zeros((0, 3), np.int32)
    axes = [np.arange(lo_i[a], hi_i[a]) for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.int32)
