"""Particle sets to watertight triangle meshes, one mesh per kind per frame.

:func:`extract_surface` builds the Zhu-Bridson field of the particles
(:mod:`icemelt.surface.field`) and runs marching cubes on it
(:mod:`icemelt.surface.marching_cubes`). Needs a running Taichi
(:func:`icemelt.runtime.init`).
"""
import logging
from typing import Dict, Iterable, Mapping

import numpy as np
import trimesh

from icemelt.core.state import KIND_BY_NAME
from icemelt.surface.field import MIN_WEIGHT, RADIUS, GridField, particle_field
# Imported under another name: icemelt.surface.marching_cubes stays the module.
from icemelt.surface.marching_cubes import marching_cubes as _marching_cubes

log = logging.getLogger(__name__)

__all__ = ["GridField", "extract_surface", "particle_field", "surfaces_by_kind"]


def extract_surface(x: np.ndarray, particle_spacing: float, grid_spacing=None, *,
                    radius=None, min_weight=None) -> trimesh.Trimesh:
    """The closed surface around particles ``x`` ((N, 3) float32, m) as a Trimesh (m).

    particle_spacing: dx (m); grid_spacing: marching-cubes cell (m), default dx / 2;
    radius: particle radius in units of dx (None: 13/24); min_weight: weight floor (-)
    (None: 0.1), see :mod:`icemelt.surface.field`. These match the scene's
    ``surface`` keys. An empty ``x`` gives an empty mesh.
    """
    x = np.asarray(x, dtype=np.float32).reshape(-1, 3)
    if x.shape[0] == 0:
        return trimesh.Trimesh()
    field = particle_field(x, particle_spacing, grid_spacing,
                           radius=RADIUS if radius is None else float(radius),
                           min_weight=MIN_WEIGHT if min_weight is None else float(min_weight))
    return _marching_cubes(field.values, field.origin, field.cell, field.iso)


def surfaces_by_kind(arrays: Mapping[str, np.ndarray], particle_spacing: float, grid_spacing=None,
                     kinds: Iterable[str] = ("ice", "water"), **options) -> Dict[str, trimesh.Trimesh]:
    """One mesh per kind name in ``kinds`` from one frame's particles.

    arrays: as from ``Particles.to_numpy()``: x (N, 3) m, kind (N,) int KIND_*, obj (N,)
    int (-1, domain walls, are skipped). Kinds without particles get an empty mesh.
    ``options`` go to :func:`extract_surface` (radius, min_weight).
    """
    x = np.asarray(arrays["x"], dtype=np.float32).reshape(-1, 3)
    kind = np.asarray(arrays["kind"])
    keep = np.asarray(arrays["obj"]) >= 0
    out = {}
    for name in kinds:
        if name not in KIND_BY_NAME:
            raise ValueError(f"unknown particle kind {name!r}; choose from {', '.join(KIND_BY_NAME)}")
        sel = keep & (kind == KIND_BY_NAME[name])
        out[name] = extract_surface(x[sel], particle_spacing, grid_spacing, **options)
        log.debug("surface of %s: %d particles, %d faces", name, int(sel.sum()), len(out[name].faces))
    return out
