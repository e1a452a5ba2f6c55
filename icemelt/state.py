"""Particle fields: one struct-of-arrays owner, allocated once when a scene is built.

Three groups (after Warp's Model/State split):
  * ``model``   per-particle constants that travel with the particle when arrays are
                reordered: mass m (kg), kind (KIND_*), obj (scene object index, -1
                for domain walls);
  * ``state``   per-particle dynamic values, also reordered: x (m), v (m/s);
  * ``scratch`` recomputed every step, never reordered: rho (kg/m^3), p (Pa),
                vol (m^3, particle volume 1/sum_j W_ij), a (m/s^2).
All fields use SOA layout, so a pass that reads only x streams only x.
"""

from dataclasses import dataclass

import numpy as np
import taichi as ti

KIND_WATER = 0
KIND_AIR = 1
KIND_ICE = 2
KIND_SOLID = 3
KIND_NAMES = ("water", "air", "ice", "solid")
KIND_BY_NAME = {n: k for k, n in enumerate(KIND_NAMES)}

ModelT = ti.types.struct(m=ti.f32, kind=ti.i32, obj=ti.i32)
StateT = ti.types.struct(x=ti.math.vec3, v=ti.math.vec3)

# Bytes per particle: model + state + their sort scratch + scratch + grid key/slot.
BYTES_PER_PARTICLE = 2 * (4 + 4 + 4) + 2 * (12 + 12) + (4 + 4 + 4 + 12) + 8


@dataclass
class ParticleArrays:
    """Host-side particle data (numpy), the input to :class:`Particles`.

    x: (N, 3) float32 m; v: (N, 3) float32 m/s; m: (N,) float32 kg;
    kind: (N,) int32 KIND_*; obj: (N,) int32 object index or -1.
    """

    x: np.ndarray
    v: np.ndarray
    m: np.ndarray
    kind: np.ndarray
    obj: np.ndarray

    @property
    def n(self) -> int:
        return int(self.x.shape[0])


class Particles:
    """Taichi fields for ``n`` particles; sizes never change after construction."""

    def __init__(self, arrays: ParticleArrays):
        n = arrays.n
        if n == 0:
            raise ValueError("a simulation needs at least one particle")
        self.n = n
        self.model = ModelT.field(shape=n, layout=ti.Layout.SOA)
        self.state = StateT.field(shape=n, layout=ti.Layout.SOA)
        self._model_tmp = ModelT.field(shape=n, layout=ti.Layout.SOA)
        self._state_tmp = StateT.field(shape=n, layout=ti.Layout.SOA)
        self.rho = ti.field(ti.f32, n)
        self.p = ti.field(ti.f32, n)
        self.vol = ti.field(ti.f32, n)
        self.a = ti.Vector.field(3, ti.f32, n)
        self.load(arrays)

    def load(self, arrays: ParticleArrays) -> None:
        self.state.x.from_numpy(np.ascontiguousarray(arrays.x, dtype=np.float32))
        self.state.v.from_numpy(np.ascontiguousarray(arrays.v, dtype=np.float32))
        self.model.m.from_numpy(np.ascontiguousarray(arrays.m, dtype=np.float32))
        self.model.kind.from_numpy(np.ascontiguousarray(arrays.kind, dtype=np.int32))
        self.model.obj.from_numpy(np.ascontiguousarray(arrays.obj, dtype=np.int32))

    @property
    def reordered(self):
        """(fields, scratch) pairs for :meth:`NeighborGrid.reorder`."""
        return (self.model, self.state), (self._model_tmp, self._state_tmp)

    def to_numpy(self) -> dict:
        """Copy of every particle field as numpy arrays (for output, not per step)."""
        return {
            "x": self.state.x.to_numpy(), "v": self.state.v.to_numpy(),
            "m": self.model.m.to_numpy(), "kind": self.model.kind.to_numpy(),
            "obj": self.model.obj.to_numpy(), "rho": self.rho.to_numpy(),
            "p": self.p.to_numpy(),
        }
