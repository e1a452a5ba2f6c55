"""The per-kind materials table that every stage reads (SPH, heat, emitters, diagnostics).

One row per particle kind (index ``KIND_*`` of :mod:`icemelt.core.state`), SI units:

  rest_density         kg/m^3   rest density in the momentum equation; air's is
                                ``air.mass_scale`` times its physical density (the
                                paper's heavier air particles, see docs/model.md)
  viscosity            Pa s     effective dynamic viscosity: physical plus Monaghan's
                                artificial term (:func:`icemelt.sph.viscosity.effective_viscosity`)
  conductivity         W/(m K)
  heat_capacity        J/(kg K)     ice's is divided by ``heat.melt_speedup`` (with the
                                latent heat, :func:`latent_heat`): the ice needs less energy
                                to warm and melt, every other material stays physical
  thermal_mass_factor  -        thermal mass / momentum mass: 1, except 1 / mass_scale for air

:class:`MaterialTable` is the host copy (decided by the model builder, stored in the
model); :class:`MaterialFields` is the same table on the device, allocated once per
simulation. Stages index it by a particle's kind instead of keeping copies of their own.
"""
import math
from dataclasses import dataclass
from typing import Sequence, Tuple

import taichi as ti

from icemelt.sph.viscosity import effective_viscosity
from icemelt.core.state import KIND_AIR, KIND_ICE, KIND_NAMES
from icemelt.core.phase import PhaseModel
from icemelt.thermal.conduction import enhancement_bound

Row = Tuple[float, float, float, float]


def heat_capacities(scene) -> Tuple[float, ...]:
    """Heat capacity by kind (J/(kg K)) as the model uses it: the ice's divided by
    ``heat.melt_speedup`` (docs/model.md, 'Melt speed-up')."""
    mats = scene.materials
    speedup = float(scene.heat.melt_speedup)
    return tuple(float(getattr(mats, name).heat_capacity) / (speedup if k == KIND_ICE else 1.0)
                 for k, name in enumerate(KIND_NAMES))


def latent_heat(scene) -> float:
    """Latent heat of fusion as the model uses it (J/kg): divided by ``heat.melt_speedup``
    (the phase model's, :class:`icemelt.core.phase.PhaseModel`)."""
    return PhaseModel.of_scene(scene).latent


@dataclass(frozen=True)
class MaterialTable:
    """Per-kind constants (see the module docstring), tuples indexed by ``KIND_*``."""

    rest_density: Row
    viscosity: Row
    conductivity: Row
    heat_capacity: Row
    thermal_mass_factor: Row

    @classmethod
    def from_scene(cls, scene, sound_speed: float) -> "MaterialTable":
        """The table of ``scene`` (a validated Scene) for SPH of sound speed c0 (m/s)."""
        mats = scene.materials
        scale = tuple(float(scene.air.mass_scale) if k == KIND_AIR else 1.0
                      for k in range(len(KIND_NAMES)))
        rest = tuple(float(getattr(mats, name).density) * f for name, f in zip(KIND_NAMES, scale))
        alpha = float(scene.sph.artificial_viscosity)
        s = float(scene.spacing)
        visc = tuple(effective_viscosity(getattr(mats, name).viscosity, r, alpha, sound_speed, s)
                     for name, r in zip(KIND_NAMES, rest))
        return cls(rest_density=rest, viscosity=visc,
                   conductivity=tuple(float(getattr(mats, k).conductivity) for k in KIND_NAMES),
                   heat_capacity=heat_capacities(scene),
                   thermal_mass_factor=tuple(1.0 / f for f in scale))

    def diffusivity_limit(self, kinds: Sequence[int], air_interface: bool = False,
                          air_factor: float = math.inf) -> float:
        """Largest k_ij / (rho c)_i over pairs of the ``kinds`` present (m^2/s); k_ij the
        harmonic mean of the pair. With ``air_interface`` (the boundary-layer model of
        :mod:`icemelt.thermal.heat`) air's conductivity toward other kinds is raised by
        its factor E <= ``air_factor`` on their side: k_ij the harmonic mean of k_other
        and E k_air, which tends to 2 k_other as E grows (``air_factor`` inf, the bound
        at any step); on the air's side the model caps its own factor so that this limit
        still holds."""
        best = 0.0
        for a in kinds:
            rc = self.rest_density[a] * self.thermal_mass_factor[a] * self.heat_capacity[a]
            for b in kinds:
                ka, kb = self.conductivity[a], self.conductivity[b]
                if ka > 0 and kb > 0:
                    k = 2 * ka * kb / (ka + kb)
                    if air_interface and (a == KIND_AIR) != (b == KIND_AIR):
                        if a == KIND_AIR:
                            continue
                        if math.isinf(air_factor):
                            k = 2 * ka
                        else:
                            k = 2 * ka * kb * air_factor / (ka + kb * air_factor)
                    best = max(best, k / rc)
        return best


@dataclass(frozen=True)
class HeatDiffusivity:
    """alpha(dt): the largest pair diffusivity of the ``kinds`` present at a step ``dt``
    (m^2/s, :meth:`MaterialTable.diffusivity_limit`), with the interface model's factor
    at its bound for that step (:func:`icemelt.thermal.conduction.enhancement_bound`):
    a fresh contact raises air's conductivity by s / sqrt(pi alpha_air dt), so the
    longer the step the less the factor, and alpha(dt) never grows with dt. ``alpha(0)``
    is the bound at any step. :func:`icemelt.core.timestep.heat_limit` takes the
    longest step that is stable at its own alpha."""

    table: MaterialTable
    kinds: Tuple[int, ...]
    interface: bool = False
    spacing: float = 0.0
    air_alpha: float = 0.0

    def __call__(self, dt: float) -> float:
        if not self.interface:
            return self.table.diffusivity_limit(self.kinds)
        factor = enhancement_bound(dt, self.spacing, self.air_alpha)
        return self.table.diffusivity_limit(self.kinds, True, factor)


@ti.data_oriented
class MaterialFields:
    """:class:`MaterialTable` on the device: f32 fields of one entry per kind."""

    def __init__(self, table: MaterialTable):
        n = len(KIND_NAMES)
        self.table = table
        self.rho0 = ti.field(ti.f32, n)   # rest density (kg/m^3)
        self.mu = ti.field(ti.f32, n)     # effective viscosity (Pa s)
        self.k = ti.field(ti.f32, n)      # conductivity (W/(m K))
        self.c = ti.field(ti.f32, n)      # heat capacity (J/(kg K))
        self.thermal_mass_factor = ti.field(ti.f32, n)    # thermal-mass factor (-)
        for i in range(n):
            self.rho0[i] = table.rest_density[i]
            self.mu[i] = table.viscosity[i]
            self.k[i] = table.conductivity[i]
            self.c[i] = table.heat_capacity[i]
            self.thermal_mass_factor[i] = table.thermal_mass_factor[i]
