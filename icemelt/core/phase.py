"""What a particle's specific enthalpy means: the enthalpy method of melting and
freezing, in one phase model (docs/model.md). The heat stage asks it for the next kind
and the temperature, the builder for the starting enthalpy, the diagnostics and the
run-folder analysis (:mod:`icemelt.io.melt`) for the unmelted share of ice.

Each particle carries its specific enthalpy h (J/kg), measured from ice at the
melting point T_m:

    ice:      h = c_ice (T - T_m)                   (h < 0)
    melting:  0 <= h <= L at T = T_m                (ice absorbing the latent heat L)
    water:    h = L + c_water (T - T_m)             (h > L)

An ice particle whose h reaches L has absorbed all its latent heat and becomes water
with the same mass, position and velocity. With refreezing, water whose h falls below
0 (it has given up all its latent heat) becomes ice again; without it, water stays
liquid and its temperature follows h = L + c_water (T - T_m) below T_m as well
(supercooled). Air and solids have h = c (T - T_m) and no phase change. L is the
model's: the scene's latent heat over ``heat.melt_speedup`` (docs/model.md,
"Melt speed-up").
"""
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import taichi as ti

from icemelt.core.state import KIND_ICE, KIND_WATER


@ti.data_oriented
@dataclass(frozen=True)
class PhaseModel:
    """The enthalpy method: latent heat L (J/kg, the model's), melting point T_m (degC),
    whether water refreezes."""

    latent: float
    t_melt: float = 0.0
    refreezing: bool = False

    @classmethod
    def of_scene(cls, scene) -> "PhaseModel":
        """The phase model of a validated scene (its ``heat`` section)."""
        heat = scene.heat
        return cls(latent=float(heat.latent_heat) / float(heat.melt_speedup),
                   t_melt=float(heat.melting_point), refreezing=bool(heat.refreezing))

    @classmethod
    def of_heat_data(cls, heat: Mapping) -> "PhaseModel":
        """The same from the ``heat`` mapping of a run folder's scene.yaml (raises
        KeyError, TypeError or ValueError where a value is missing or not a number)."""
        return cls(latent=float(heat["latent_heat"]) / float(heat.get("melt_speedup", 1.0)),
                   t_melt=float(heat.get("melting_point", 0.0)),
                   refreezing=bool(heat.get("refreezing", False)))

    # -- on the host ---------------------------------------------------------------------
    def enthalpy(self, kind: np.ndarray, T: np.ndarray, c: np.ndarray) -> np.ndarray:
        """h (J/kg, float32) of particles of ``kind`` at temperature ``T`` (degC); ``c``
        the heat capacity by kind (J/kg K)."""
        kind = np.asarray(kind)
        dT = np.asarray(T, np.float64) - self.t_melt
        h = np.asarray(c)[kind] * dT
        water = kind == KIND_WATER
        h[water] = self.latent + np.asarray(c)[KIND_WATER] * dT[water]
        return h.astype(np.float32)

    def unmelted_np(self, h: np.ndarray) -> np.ndarray:
        """The share of an ice particle not yet melted (-), from its enthalpy."""
        return 1.0 - np.clip(np.asarray(h, np.float64) / self.latent, 0.0, 1.0)

    # -- on the device -------------------------------------------------------------------
    @ti.func
    def temperature(self, kind, h, c_ice, c_water, c_kind):
        """T (degC) from the enthalpy h (J/kg) of a particle of ``kind``."""
        t_melt = ti.static(self.t_melt)
        latent = ti.static(self.latent)
        T = t_melt + h / c_kind
        if kind == KIND_ICE or (ti.static(self.refreezing) and kind == KIND_WATER):
            if h < 0.0:
                T = t_melt + h / c_ice
            elif h <= latent:
                T = t_melt
            else:
                T = t_melt + (h - latent) / c_water
        elif kind == KIND_WATER:
            T = t_melt + (h - latent) / c_water
        return T

    @ti.func
    def next_kind(self, kind, h):
        """Ice that has absorbed all its latent heat melts; with refreezing, water that
        has given all of it up freezes."""
        k = kind
        if kind == KIND_ICE and h >= ti.static(self.latent):
            k = KIND_WATER
        if ti.static(self.refreezing):
            if kind == KIND_WATER and h < 0.0:
                k = KIND_ICE
        return k

    @ti.func
    def unmelted(self, h):
        """The share of an ice particle not yet melted (-), from its enthalpy."""
        return 1.0 - ti.math.clamp(h / ti.static(self.latent), 0.0, 1.0)
