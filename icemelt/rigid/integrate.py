"""Rigid-body time integration with a unit quaternion (Tanaka, Sakai & Koshizuka 2007, §2.2).

State per body: centre of mass c (m), orientation q = (w, x, y, z), linear momentum
P (kg m/s), angular momentum L (kg m^2/s). With the world inertia
I = R I0 R^T (I0 in the body frame) the angular velocity is w = I^-1 L. One step:

    P += dt F,  L += dt tau,  c += dt P / M                    (symplectic Euler)
    q += dt/2 (0, w) q,  q /= |q|                              (dq/dt = 1/2 w q)

L is the state, so a torque-free body keeps it exactly; w follows from L.
"""
import taichi as ti


@ti.func
def quat_mul(a, b):
    """Hamilton product of quaternions (w, x, y, z)."""
    return ti.Vector([a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                      a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                      a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                      a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]])


@ti.func
def quat_to_matrix(q):
    """Rotation matrix of the unit quaternion q = (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ti.Matrix([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@ti.func
def angular_velocity(R, I0_inv, L):
    """w = R I0^-1 R^T L (rad/s)."""
    return R @ (I0_inv @ (R.transpose() @ L))


@ti.func
def advance_orientation(q, w, dt):
    """q after dt at angular velocity w, renormalised."""
    dq = quat_mul(ti.Vector([0.0, w[0], w[1], w[2]]), q)
    return (q + (0.5 * dt) * dq).normalized()
