"""Time-step limits (Monaghan 1992; Morris et al. 1997): the dt of the step's last stage
(docs/architecture.md, "The step").

The step is the smallest of: the CFL limit cfl s / (c0 + v_max), the force limit
0.25 sqrt(s / a_max), the viscous limit 0.125 s^2 / nu_max, the heat-diffusion
limit HEAT_DT_COEFF s^2 / alpha and ``time.max_dt``, with s the spacing (=
smoothing length) and alpha the largest pair diffusivity (ice's raised by heat.melt_speedup)
at the step itself (:func:`heat_limit`: the interface model raises air's conductance
less over a longer step);
the contact springs of rigid ice (0.1 sqrt(m_p / k)) bound the rigid stage's sub-steps
only (:mod:`icemelt.rigid.substeps`), not the step.
"""
import math
from dataclasses import dataclass
from typing import Tuple

from icemelt.core.state import KIND_AIR, KIND_WATER

#: Heat-diffusion step limit dt <= HEAT_DT_COEFF s^2 / alpha. The explicit conduction
#: scheme's fastest (checkerboard) mode on the lattice decays at 5.8 alpha / s^2, so
#: stability ends at 0.34; 0.25 keeps a margin.
HEAT_DT_COEFF = 0.25

#: What can set a step's dt (:meth:`StepLimits.limited_by`), and the first step's.
#: (New names go at the end: a checkpoint keeps the index.)
LIMIT_NAMES = ("cfl", "force", "viscous", "heat", "max_dt", "first step", "radiation")


@dataclass
class StepLimits:
    """Time-step limits (s): CFL (sound + flow), force, viscous, heat; ``dt`` the
    smallest. ``contact`` is the rigid sub-step limit, not part of ``dt``."""

    cfl: float
    force: float
    viscous: float
    heat: float
    dt: float
    contact: float = math.inf
    max_dt: float = math.inf
    terms: Tuple[Tuple[str, float], ...] = ()   # (name, s) of the terms' own limits

    def limited_by(self) -> str:
        """Which limit set ``dt``: cfl, force, viscous, heat, a term's (by its name)
        or max_dt (the first of equal ones in that order)."""
        for name in ("cfl", "force", "viscous", "heat"):
            if getattr(self, name) <= self.dt:
                return name
        for name, limit in self.terms:
            if limit <= self.dt:
                return name
        return "max_dt"


def heat_limit(spacing: float, alpha, other: float) -> float:
    """The heat-diffusion limit (s): HEAT_DT_COEFF s^2 / alpha, for ``alpha`` a number
    (m^2/s) or a function alpha(dt) of the step that never grows with dt
    (:class:`icemelt.sim.materials.HeatDiffusivity`). Then the limit is the one at the
    step the other limits allow (``other``, s) when that step is stable at its own
    alpha; else the longest step that is, found from below: dt_{k+1} = c / alpha(dt_k)
    starting at the bound at any step, c / alpha(0). Each iterate is stable at its own
    step (it is at most the fixed point, and alpha(dt_{k+1}) <= alpha(dt_k))."""
    c = HEAT_DT_COEFF * spacing * spacing
    if not callable(alpha):
        return c / alpha if alpha > 0 else math.inf
    at_other = alpha(other)
    if at_other <= 0.0:
        return math.inf
    if other * at_other <= c:
        return c / at_other
    dt = c / alpha(0.0)
    for _ in range(40):
        longer = c / alpha(dt)
        if longer <= dt * (1.0 + 1e-6):
            break
        dt = longer
    return dt


def step_limits(params, materials, scene, alpha_heat, a_max: float, v_max: float,
                rigid=None, terms: Tuple[Tuple[str, float], ...] = ()) -> StepLimits:
    """The limits of the module docstring for SPH ``params`` (SPHParams), the
    ``materials`` table, the heat pass's largest pair diffusivity ``alpha_heat``
    (:func:`heat_limit`: a number, or a function of the step), max |a| (m/s^2) and max
    |v| (m/s) of the last step, the
    rigid contact parameters (RigidParams or None) and the (name, s) limits of the
    heat pass's terms other than conduction (``ThermalParams.term_limits``). With
    sph.frozen only the heat limits and heat.max_dt apply."""
    s = params.spacing
    own = min((limit for _, limit in terms), default=math.inf)
    if scene.sph.frozen:
        heat = heat_limit(s, alpha_heat, min(scene.heat.max_dt, own))
        return StepLimits(cfl=math.inf, force=math.inf, viscous=math.inf, heat=heat,
                          dt=min(scene.heat.max_dt, heat, own), max_dt=scene.heat.max_dt,
                          terms=tuple(terms))
    nu = max(materials.viscosity[k] / materials.rest_density[k] for k in (KIND_WATER, KIND_AIR))
    cfl = scene.time.cfl * s / (params.sound_speed + v_max)
    force = 0.25 * math.sqrt(s / a_max) if a_max > 0 else math.inf
    viscous = 0.125 * s * s / nu if nu > 0 else math.inf
    contact = rigid.dt_limit if rigid is not None else math.inf
    heat = heat_limit(s, alpha_heat, min(scene.time.max_dt, cfl, force, viscous, own))
    return StepLimits(cfl=cfl, force=force, viscous=viscous, heat=heat, contact=contact,
                      dt=min(scene.time.max_dt, cfl, force, viscous, heat, own),
                      max_dt=scene.time.max_dt, terms=tuple(terms))
