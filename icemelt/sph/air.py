"""The particle air model of Domaradzki et al. 2014.

eq. (5): each air particle's rest density falls with its temperature,
    rho0(T) = rho0 / (1 + T theta),   T in degC, rho0 the rest density at 0 degC;
theta = 1/273.15 per degC is the ideal gas at constant pressure.
eq. (4): air pressure is clipped at zero, p = k max(rho - rho0(T), 0), which removes
the attraction between particles at interfaces.
eq. (6): an optional extra force against gravity, F_b = sigma / (T_max - T_i),
strengthening the rise of warm air (sigma = 0 switches it off).
"""
import taichi as ti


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
