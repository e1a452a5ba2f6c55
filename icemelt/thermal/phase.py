"""Enthalpy method for melting and freezing (the phase stage of docs/architecture.md,
"The step"; docs/model.md).

Each particle carries its specific enthalpy h (J/kg), measured from ice at the
melting point T_m:

    ice:      h = c_ice (T - T_m)                   (h < 0)
    melting:  0 <= h <= L at T = T_m                (ice absorbing the latent heat L)
    water:    h = L + c_water (T - T_m)             (h > L)

An ice particle whose h reaches L has absorbed all its latent heat and becomes water
with the same mass, position and velocity. With refreezing, water whose h falls below
0 (it has given up all its latent heat) becomes ice again; without it, water stays
liquid and its temperature follows h = L + c_water (T - T_m) below T_m as well
(supercooled). Air and solids have h = c (T - T_m) and no phase change.
"""
import numpy as np
import taichi as ti

from icemelt.core.state import KIND_ICE, KIND_WATER


def enthalpy_np(kind: np.ndarray, T: np.ndarray, c: np.ndarray, latent: float, t_melt: float) -> np.ndarray:
    """h (J/kg) of particles of ``kind`` at temperature ``T`` (degC); ``c`` by kind (J/kg K)."""
    kind = np.asarray(kind)
    dT = np.asarray(T, np.float64) - t_melt
    h = c[kind] * dT
    water = kind == KIND_WATER
    h[water] = latent + c[KIND_WATER] * dT[water]
    return h.astype(np.float32)


@ti.func
def temperature_of(kind, h, c_ice, c_water, c_kind, latent, t_melt, refreezing: ti.template()):
    """T (degC) from the enthalpy h (J/kg) of a particle of ``kind``."""
    T = t_melt + h / c_kind
    if kind == KIND_ICE or (ti.static(refreezing) and kind == KIND_WATER):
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
def next_kind(kind, h, latent, refreezing: ti.template()):
    """Ice that has absorbed all its latent heat melts; with refreezing, water that has
    given all of it up freezes."""
    k = kind
    if kind == KIND_ICE and h >= latent:
        k = KIND_WATER
    if ti.static(refreezing):
        if kind == KIND_WATER and h < 0.0:
            k = KIND_ICE
    return k
