"""Constants the builder derives from a scene before any field exists: the air's
reference density and diffusivity, the rest densities of the scene's materials, and the
sound speed c0 from what can move fast (docs/model.md, "Pressure"; Monaghan 1994)."""
import math

import numpy as np

from icemelt.core.state import KIND_ICE, KIND_NAMES, KIND_SOLID, KIND_WATER


def air_reference_density(scene) -> float:
    """rho_ref of the air's pressure split (icemelt.sph.wcsph): eq. (5)'s rest density at
    the fill temperature, times air.mass_scale (kg/m^3)."""
    rho = float(scene.materials.air.density) * float(scene.air.mass_scale)
    return rho / (1.0 + float(scene.air.temperature) * float(scene.air.theta))


def air_diffusivity(scene) -> float:
    """The air's physical thermal diffusivity k / (rho c) at its rest density (m^2/s)."""
    air = scene.materials.air
    return float(air.conductivity) / (float(air.density) * float(air.heat_capacity))


def rest_density(scene, kind: int) -> float:
    """The scene's material density of ``kind`` (kg/m^3)."""
    return float(getattr(scene.materials, KIND_NAMES[kind]).density)


#: Sound speed over the fastest speed of each source (Monaghan 1994): density varies by
#: about (v / c0)^2, 1% for columns of water and the air's flow; melt water and falling
#: ice arrive as drops and thin films or as a body, which compress only themselves and
#: only for a moment, and 4% there is allowed.
MACH_FLOW = 0.1
MACH_DROP = 0.2


def sound_speed_default(scene, built) -> float:
    """c0 (m/s) from what can move fast (docs/model.md, "Pressure"): the largest of
    sqrt(2 |g| H) / MACH_FLOW for the highest water H above the floor (a column
    collapsing), sqrt(2 |g| H_ice) / MACH_DROP for the highest ice (melt water and
    bodies falling from its top), with air the emitters' push speeds and the buoyant
    speed sqrt(|g| H_dom rho_ratio) over MACH_FLOW (H_dom the domain height, rho_ratio
    the largest eq. (5) density contrast of the temperatures the scene starts from and
    drives to), and the fastest initial speed over MACH_FLOW. The air column's own height
    does not count: still air only compresses by |g| H / c0^2, small against the
    thermal contrasts that drive it."""
    g = float(np.linalg.norm(scene.gravity))
    p = built.particles
    speeds = [float(np.max(np.linalg.norm(p.v, axis=1))) / MACH_FLOW if p.n else 0.0]
    if g > 0:
        gdir = -np.asarray(scene.gravity, np.float64) / g
        heights = [float(np.dot(c, gdir)) for c in corners(scene)]
        floor = min(heights)
        for kind, mach in ((KIND_WATER, MACH_FLOW), (KIND_ICE, MACH_DROP)):
            sel = p.kind == kind
            if sel.any():
                height = float(np.max(p.x[sel] @ gdir)) - floor + lattice_half(built)
                speeds.append(math.sqrt(2.0 * g * max(height, built.lattice.spacing)) / mach)
        if scene.air.enabled and scene.air.theta > 0:
            temps = [float(t) for t in p.T[p.kind != KIND_SOLID]] if p.n else []
            temps += [float(e.temperature) for e in scene.emitters if e.temperature is not None]
            if scene.domain.wall_temperature is not None:
                temps.append(float(scene.domain.wall_temperature))
            if temps:
                lo_t, hi_t = min(temps), max(temps)
                contrast = scene.air.theta * (hi_t - lo_t) / (1.0 + scene.air.theta * lo_t)
                speeds.append(math.sqrt(g * (max(heights) - floor) * contrast) / MACH_FLOW)
    if scene.air.enabled:
        speeds += [float(np.linalg.norm(e.velocity)) / MACH_FLOW for e in scene.emitters]
    return max(max(speeds), 1.0)


def lattice_half(built) -> float:
    return 0.5 * built.lattice.spacing


def corners(scene):
    """The eight corners of the scene's domain (m)."""
    lo, hi = scene.domain.lo, scene.domain.hi
    return [np.array([(lo, hi)[a][0], (lo, hi)[b][1], (lo, hi)[c][2]])
            for a in (0, 1) for b in (0, 1) for c in (0, 1)]
