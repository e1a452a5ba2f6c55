"""The particle air model of Domaradzki et al. 2014.

eq. (5): each air particle's rest density falls with its temperature,
    rho0(T) = rho0 / (1 + T theta),   T in degC, rho0 the rest density at 0 degC;
theta = 1/273.15 per degC is the ideal gas at constant pressure.
eq. (4): air pressure is clipped at zero, p = k max(rho - rho0(T), 0), which removes
the attraction between particles at interfaces.
eq. (6): an optional extra force against gravity, F_b = sigma / (T_max - T_i),
strengthening the rise of warm air (sigma = 0 switches it off).

Air's pressure is its deviation from the hydrostatic pressure of reference air
(``air_reference_density`` rho_ref, the rest density at the fill temperature
``air.temperature``): with p = p_h + p', dp_h/dz = -rho_ref g, the air's momentum
equation rho a = -grad p + rho g is exactly rho a = -grad p' + (rho - rho_ref) g (with
eq. 6 on, g is the reference air's whole body force, its lift included). The
pair term carries p' = c0^2 (rho - rho0(T)) (eq. 5), clipped where the absolute
pressure p_h + p' would fall below zero (eq. 4; p_h is zero at the top of the domain),
and the weight of the reference air, -rho_ref g / rho per unit mass, is carried
analytically.
Air at the reference temperature then starts in balance at its rest density, and the
pressure the lattice of air sits under is p', not the room's hydrostatic pressure: the
pair term's part -2 p_i V_i sum_j V_j grad W_ij, which pushes a displaced particle
back toward its lattice site with a stiffness ~ p_i, held buoyant air still when p_i
was rho g z (10-300 times the buoyant stresses; docs/validation.md). The same body
force enters the boundary pressure below. (The split is the one of Boussinesq SPH,
e.g. Szewc, Pozorski & Taniere 2011, without the Boussinesq approximation: density
and rest density still follow eq. 5.)

Heavy air (``air.mass_scale``, the paper's heavier air particles): air's pressure and
artificial viscosity are mass_scale times their physical values, which is what keeps
air from being crushed under water. Water and ice must not feel that: the pair forces
of air particles on water and on ice are multiplied by ``air_force_scale`` =
1 / mass_scale, the pressure and drag of air at its physical density, while air feels
the full pair force, as its own equation is scaled. Counted with the air's physical
mass (m / mass_scale), momentum is still exchanged pairwise and conserved: the water or
ice particle gains F / mass_scale, the air particle loses F of its scaled momentum.
"""
import taichi as ti

from icemelt.core.state import KIND_AIR
from icemelt.core.terms import Term


@ti.func
def air_rest_density(rho0, T, theta):
    """eq. (5) (kg/m^3); T in degC."""
    return rho0 / (1.0 + T * theta)


@ti.func
def buoyancy_acceleration(T, sigma, t_max):
    """eq. (6): magnitude of the upward acceleration (m/s^2); zero at and above T_max."""
    a = 0.0
    if T < t_max:
        a = sigma / (t_max - T)
    return a


def reference_lift(params) -> float:
    """Eq. (6)'s lift on the reference air (m/s^2), part of its body force (the pressure
    split of :mod:`icemelt.sph.wcsph`); 0 without gravity or without eq. (6)."""
    gnorm = sum(c * c for c in params.gravity) ** 0.5
    if gnorm > 0 and params.buoyancy_sigma > 0 and params.air_reference_temperature < params.buoyancy_t_max:
        return params.buoyancy_sigma / (params.buoyancy_t_max - params.air_reference_temperature)
    return 0.0


@ti.data_oriented
class ReferenceWeight(Term, name="reference_weight", stage="forces",
                      citation="pressure split p = p_h + p' (Szewc, Pozorski & Taniere 2011, "
                               "without Boussinesq)",
                      docs="docs/model.md#water-and-air-in-one-system"):
    """The weight of the reference air, -(g + b_ref up) rho_ref / rho per unit mass, carried
    analytically on air (the pressure split of :mod:`icemelt.sph.wcsph`): a per-particle
    term of the force pass, on when the scene has air (``air_reference_density`` > 0)."""

    @classmethod
    def params_of(cls, scene, ctx):
        params = ctx.stage_params
        return True if params.air_reference_density > 0.0 else None

    def __init__(self, sph, params):
        super().__init__(sph, params)
        p = sph.params
        self.lift = reference_lift(p)
        self.gravity = p.gravity
        self.up = p.up
        self.rho_ref = float(p.air_reference_density)

    @ti.func
    def finish(self, i, acc: ti.template()):
        a = ti.Vector([0.0, 0.0, 0.0])
        if acc.kind == KIND_AIR:
            f_ref = ti.Vector(ti.static(self.gravity)) + ti.Vector(ti.static(self.up)) * ti.static(self.lift)
            a = -(f_ref * (ti.static(self.rho_ref) / self.particles.rho[i]))
        return a


@ti.data_oriented
class Buoyancy(Term, name="buoyancy", stage="forces",
               citation="Domaradzki et al. 2014, eq. (6)", docs="docs/model.md#air-model-eq-5-and-6"):
    """Eq. (6): sigma / (T_max - T) against gravity on air, a per-particle term of the
    force pass; on when ``air.buoyancy_sigma`` > 0."""

    @classmethod
    def params_of(cls, scene, ctx):
        return True if ctx.stage_params.buoyancy_sigma > 0.0 else None

    def __init__(self, sph, params):
        super().__init__(sph, params)
        self.up = sph.params.up
        self.sigma = float(sph.params.buoyancy_sigma)
        self.t_max = float(sph.params.buoyancy_t_max)

    @ti.func
    def finish(self, i, acc: ti.template()):
        a = ti.Vector([0.0, 0.0, 0.0])
        if acc.kind == KIND_AIR:
            a = ti.Vector(ti.static(self.up)) * buoyancy_acceleration(
                self.particles.state.T[i], ti.static(self.sigma), ti.static(self.t_max))
        return a
