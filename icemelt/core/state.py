"""Particle fields: one struct-of-arrays owner, allocated once when a scene is built.

Three groups (after Warp's Model/State split; here ``attrs``, as ``model`` names the
built scene, :class:`icemelt.sim.builder.Model`):
  * ``attrs``   per-particle constants that travel with the particle when arrays are
                reordered: mass m (kg, the mass in the momentum equation), kind
                (KIND_*; changes only when ice melts or water freezes), obj (scene
                object index, -1 for domain walls), flags (FLAG_*), body (rigid
                body index of an ice particle, -1 for none; changes when ice melts
                or a body splits), r0 (m, vec3, offset from the body's centre of
                mass in the body frame; meaningful only when body >= 0);
  * ``state``   per-particle dynamic values, also reordered: x (m), v (m/s),
                enthalpy (J/kg, specific enthalpy; 0 = ice at the melting point; ``h``
                in particle files and checkpoints), T (degC, follows from the
                enthalpy and kind), contact_age (s, ``tc`` in files; how long an air particle
                has been in contact with other kinds: the interface model of
                :mod:`icemelt.thermal.heat`; 0 for every other particle);
  * ``scratch`` recomputed every step, never reordered: rho (kg/m^3), p (Pa),
                vol (m^3, particle volume 1/sum_j W_ij), a (m/s^2), k_cond (W/(m K),
                0 when insulated), contact (1 for air next to other kinds this step).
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

#: flags: the particle keeps its temperature / exchanges no heat
FLAG_FIXED_T = 1
FLAG_INSULATED = 2

AttrsT = ti.types.struct(m=ti.f32, kind=ti.i32, obj=ti.i32, flags=ti.i32, body=ti.i32,
                         r0=ti.math.vec3)
StateT = ti.types.struct(x=ti.math.vec3, v=ti.math.vec3, enthalpy=ti.f32, T=ti.f32,
                         contact_age=ti.f32)

#: Bytes per particle: attrs + state, their sort scratch, scratch fields, grid
#: key/slot, the boundary flag and a neighbour list of MAX_NEIGHBORS (64) entries.
#: Rigid ice adds two i32 labels per particle (connected components).
BYTES_PER_PARTICLE = 2 * 32 + 2 * 36 + (4 + 4 + 4 + 12 + 8) + 8 + 4 + 4 * 65 + 8


@dataclass
class ParticleArrays:
    """Host-side particle data (numpy), the input to :class:`Particles`.

    x: (N, 3) float32 m; v: (N, 3) float32 m/s; m: (N,) float32 kg;
    kind: (N,) int32 KIND_*; obj: (N,) int32 object index or -1;
    h: (N,) float32 J/kg specific enthalpy; T: (N,) float32 degC (consistent with h);
    flags: (N,) int32 FLAG_*; body: (N,) int32 rigid-body label, default the object
    index for ice and -1 otherwise (the rigid stage turns labels into bodies);
    tc: (N,) float32 s, contact age of air (0 by default).
    """

    x: np.ndarray
    v: np.ndarray
    m: np.ndarray
    kind: np.ndarray
    obj: np.ndarray
    h: np.ndarray = None
    T: np.ndarray = None
    flags: np.ndarray = None
    body: np.ndarray = None
    tc: np.ndarray = None

    def __post_init__(self):
        n = self.n
        if self.tc is None:
            self.tc = np.zeros(n, np.float32)
        if self.h is None:
            self.h = np.zeros(n, np.float32)
        if self.T is None:
            self.T = np.zeros(n, np.float32)
        if self.flags is None:
            self.flags = np.zeros(n, np.int32)
        if self.body is None:
            self.body = np.where(np.asarray(self.kind) == KIND_ICE, self.obj, -1).astype(np.int32)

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
        self.attrs = AttrsT.field(shape=n, layout=ti.Layout.SOA)
        self.state = StateT.field(shape=n, layout=ti.Layout.SOA)
        self._attrs_tmp = AttrsT.field(shape=n, layout=ti.Layout.SOA)
        self._state_tmp = StateT.field(shape=n, layout=ti.Layout.SOA)
        self.rho = ti.field(ti.f32, n)
        self.p = ti.field(ti.f32, n)
        self.vol = ti.field(ti.f32, n)
        self.a = ti.Vector.field(3, ti.f32, n)
        self.contact = ti.field(ti.i32, n)   # air next to other kinds this step (0/1)
        self.k_cond = ti.field(ti.f32, n)   # conductivity, 0 if insulated (W/(m K))
        self.load(arrays)

    def load(self, arrays: ParticleArrays) -> None:
        self.state.x.from_numpy(np.ascontiguousarray(arrays.x, dtype=np.float32))
        self.state.v.from_numpy(np.ascontiguousarray(arrays.v, dtype=np.float32))
        self.attrs.m.from_numpy(np.ascontiguousarray(arrays.m, dtype=np.float32))
        self.attrs.kind.from_numpy(np.ascontiguousarray(arrays.kind, dtype=np.int32))
        self.attrs.obj.from_numpy(np.ascontiguousarray(arrays.obj, dtype=np.int32))
        self.attrs.flags.from_numpy(np.ascontiguousarray(arrays.flags, dtype=np.int32))
        self.attrs.body.from_numpy(np.ascontiguousarray(arrays.body, dtype=np.int32))
        self.attrs.r0.from_numpy(np.zeros((arrays.n, 3), np.float32))
        self.state.enthalpy.from_numpy(np.ascontiguousarray(arrays.h, dtype=np.float32))
        self.state.T.from_numpy(np.ascontiguousarray(arrays.T, dtype=np.float32))
        self.state.contact_age.from_numpy(np.ascontiguousarray(arrays.tc, dtype=np.float32))

    @property
    def reordered(self):
        """(fields, scratch) pairs for :meth:`NeighborGrid.reorder`."""
        return (self.attrs, self.state), (self._attrs_tmp, self._state_tmp)

    def to_numpy(self) -> dict:
        """Copy of every particle field as numpy arrays (for output, not per step)."""
        return {
            "x": self.state.x.to_numpy(), "v": self.state.v.to_numpy(),
            "m": self.attrs.m.to_numpy(), "kind": self.attrs.kind.to_numpy(),
            "obj": self.attrs.obj.to_numpy(), "rho": self.rho.to_numpy(),
            "p": self.p.to_numpy(), "h": self.state.enthalpy.to_numpy(), "T": self.state.T.to_numpy(),
            "flags": self.attrs.flags.to_numpy(), "body": self.attrs.body.to_numpy(),
        }
