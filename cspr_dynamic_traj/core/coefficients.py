"""
The coefficients of mu_i (eqs. 20-22, 25) in a form shared by scalar and batch checks.

Every function here uses only arithmetic on 3-tuples whose components are either Python
floats (one ellipse: fast, no numpy overhead) or numpy arrays of shape (N,) (a batch).

Sign convention (frame-free, so any anchor order works): with ``u_i`` the unit vector from
the end effector to anchor i, Newton's law ``sum tau_i u_i = m (p_ddot - g)`` gives, by
Cramer's rule, ``tau_i = m rho_i mu_i / |D(p)|`` where
``mu_i = sigma (p_ddot - g) . nu_i(p)``, ``nu_i(p) = (a_j - p) x (a_k - p)`` for cyclic
(i, j, k), ``D(p) = det[a_1 - p, a_2 - p, a_3 - p]`` and ``sigma`` the sign of the anchor
triangle's z normal. Below the anchor plane ``sign D = sigma``, so ``tau_i > 0`` iff
``mu_i > 0`` (eq. 13). ``lambda_i = sigma nu_i(p_C)`` is eq. (4) oriented so that
``lambda_zi > 0`` is the static-workspace condition in a z-up frame.
"""

from typing import Any, NamedTuple

from .robot import CYCLIC, Robot


class EllipseVectors(NamedTuple):
    """An ellipse as p_C, p_dc, p_ds [m] (eq. 22): 3-tuples of floats or of (N,) arrays."""

    center: tuple
    p_dc: tuple
    p_ds: tuple


class CableCoefficients(NamedTuple):
    """
    The eq. (22) coefficients of one cable, with eq. (25)'s alpha, beta, gamma.

    mu_i = C_i cos(psi) + D_i sin(psi) + E_i (eq. 20) with C_i = C_{i,a} psi_ddot +
    C_{i,v} psi_dot^2 + C_{i,c}, D_i alike and E_i = E_{i,a} psi_ddot + E_{i,c} (eq. 21);
    ``lam`` is lambda_i (eq. 4) oriented z up [m^2].
    """

    lam: tuple
    c_a: Any
    d_a: Any
    c_v: Any
    d_v: Any
    c_c: Any
    d_c: Any
    e_a: Any
    e_c: Any
    alpha: Any
    beta: Any
    gamma: Any


class PlaneCoefficients(NamedTuple):
    """Q_0, Q_s, Q_c of eq. (11) for the upward unit normal, in metres."""

    q0: Any
    qs: Any
    qc: Any


def vectors_from_sinusoid(center: tuple, amplitude: tuple, phase: tuple, sin: Any,
                          cos: Any) -> EllipseVectors:
    """Return p_dc = A cos(phi), p_ds = A sin(phi) componentwise (eq. 22), with sin and cos."""
    p_dc = tuple(amplitude[n] * cos(phase[n]) for n in range(3))
    p_ds = tuple(amplitude[n] * sin(phase[n]) for n in range(3))
    return EllipseVectors(center, p_dc, p_ds)


def plane(robot: Robot, ev: EllipseVectors) -> PlaneCoefficients:
    """Return Q_0, Q_s, Q_c: height above the anchor plane Q_0 + Q_s sin + Q_c cos (eq. 10)."""
    n = robot.n_up
    inv = 1.0 / robot.normal_norm
    a1 = robot.a[0]
    q0 = (dot(n, (ev.center[0] - a1[0], ev.center[1] - a1[1], ev.center[2] - a1[2]))) * inv
    return PlaneCoefficients(q0, dot(n, ev.p_dc) * inv, dot(n, ev.p_ds) * inv)


def cable(robot: Robot, ev: EllipseVectors, i: int) -> CableCoefficients:
    """
    Return the coefficients of mu_i = C_i cos(psi) + D_i sin(psi) + E_i for cable i (eqs. 21-22).

    Parameters
    ----------
    robot : Robot
        The anchors and gravity.
    ev : EllipseVectors
        The ellipse.
    i : int
        The cable, 0..2.

    """
    _, j, k = CYCLIC[i]
    s, g = robot.sigma, robot.gravity
    c = ev.center
    aj, ak = robot.a[j], robot.a[k]
    vj = (aj[0] - c[0], aj[1] - c[1], aj[2] - c[2])
    vk = (ak[0] - c[0], ak[1] - c[1], ak[2] - c[2])
    nu = cross(vj, vk)
    lam = (s * nu[0], s * nu[1], s * nu[2])
    e1, e2 = ev.p_dc, ev.p_ds
    b = robot.b[i]
    lam_e1 = dot(lam, e1)
    lam_e2 = dot(lam, e2)
    c_a, d_a = lam_e1, -lam_e2
    c_v, d_v = -lam_e2, -lam_e1
    # gravity (0, 0, -g): g . (b x e) reduces to -g (b x e)_z
    c_c = s * g * (b[0] * e2[1] - b[1] * e2[0])
    d_c = s * g * (b[0] * e1[1] - b[1] * e1[0])
    e_a = s * dot(b, cross(e2, e1))
    e_c = g * lam[2]
    alpha = c_v * c_v + d_v * d_v
    beta = c_c * c_v + d_c * d_v
    gamma = c_c * c_c + d_c * d_c - e_c * e_c
    return CableCoefficients(lam, c_a, d_a, c_v, d_v, c_c, d_c, e_a, e_c, alpha, beta, gamma)


def cables(robot: Robot, ev: EllipseVectors) -> tuple:
    """Return the coefficients of the three cables."""
    return tuple(cable(robot, ev, i) for i in range(3))


def dot(u: tuple, v: tuple) -> Any:
    """Dot product of two 3-tuples."""
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def cross(u: tuple, v: tuple) -> tuple:
    """Cross product of two 3-tuples."""
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
