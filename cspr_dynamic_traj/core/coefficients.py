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
    """
    An ellipse as p_C, p_dc, p_ds [m] (eqs. 1, 22): 3-tuples of floats or of (N,) arrays.

    ``p(psi) = p_C + p_dc sin(psi) + p_ds cos(psi)``.

    Attributes
    ----------
    center : tuple
        p_C, the centre [m].
    p_dc : tuple
        p_{d,c} = (x_A cos(phi_x), y_A cos(phi_y), z_A cos(phi_z)) [m], eq. (22).
    p_ds : tuple
        p_{d,s} = (x_A sin(phi_x), y_A sin(phi_y), z_A sin(phi_z)) [m], eq. (22).

    """

    center: tuple
    p_dc: tuple
    p_ds: tuple


class CableCoefficients(NamedTuple):
    """
    The eq. (22) coefficients of one cable, with eq. (25)'s alpha, beta, gamma.

    mu_i = C_i cos(psi) + D_i sin(psi) + E_i (eq. 20) with C_i = C_{i,a} psi_ddot +
    C_{i,v} psi_dot^2 + C_{i,c}, D_i alike and E_i = E_{i,a} psi_ddot + E_{i,c} (eq. 21).
    Each field is a float, or an (N,) array for a batch; mu_i is in m^3/s^2.

    Attributes
    ----------
    lam : tuple
        lambda_i (eq. 4) oriented z up [m^2].
    c_a, d_a : float or array
        C_{i,a}, D_{i,a} of eq. (22) [m^3], the psi_ddot coefficients.
    c_v, d_v : float or array
        C_{i,v} = D_{i,a}, D_{i,v} = -C_{i,a} of eq. (22) [m^3], the psi_dot^2 coefficients.
    c_c, d_c : float or array
        C_{i,c}, D_{i,c} of eq. (22) [m^3/s^2], the gravity terms.
    e_a : float or array
        E_{i,a} = v_kj . n_e of eq. (22) [m^3].
    e_c : float or array
        E_{i,c} = g lambda_zi of eq. (22) [m^3/s^2].
    alpha, beta, gamma : float or array
        alpha_i [m^6], beta_i [m^6/s^2], gamma_i [m^6/s^4] of eq. (25).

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
    """
    Q_0, Q_s, Q_c of eq. (11) for the upward unit normal, in metres.

    The height of p(psi) above the anchor plane is ``Q_0 + Q_s sin(psi) + Q_c cos(psi)``
    (eq. 10); eq. (12) asks ``Q_s^2 + Q_c^2 < Q_0^2`` with Q_0 < 0.

    Attributes
    ----------
    q0 : float or array
        Q_0, the centre's height above the plane [m] (< 0 below).
    qs, qc : float or array
        Q_s, Q_c, the heights of p_dc and p_ds above the plane through a_1 [m].

    """

    q0: Any
    qs: Any
    qc: Any


def vectors_from_sinusoid(center: tuple, amplitude: tuple, phase: tuple, sin: Any,
                          cos: Any) -> EllipseVectors:
    """
    Return the EllipseVectors of eq. (1)'s sinusoid: p_dc = A cos(phi), p_ds = A sin(phi).

    Parameters
    ----------
    center : tuple
        p_C = (x_C, y_C, z_C) [m]: floats, or (N,) arrays.
    amplitude : tuple
        (x_A, y_A, z_A) [m], like center.
    phase : tuple
        (phi_x, phi_y, phi_z) [rad], like center.
    sin, cos : callable
        ``math.sin``, ``math.cos`` for floats, ``np.sin``, ``np.cos`` for arrays.

    Returns
    -------
    EllipseVectors
        p_C, p_{d,c}, p_{d,s} of eq. (22) [m].

    """
    p_dc = tuple(amplitude[n] * cos(phase[n]) for n in range(3))
    p_ds = tuple(amplitude[n] * sin(phase[n]) for n in range(3))
    return EllipseVectors(center, p_dc, p_ds)


def plane(robot: Robot, ev: EllipseVectors) -> PlaneCoefficients:
    """
    Return Q_0, Q_s, Q_c of eqs. (10)-(11): the height above the anchor plane.

    Parameters
    ----------
    robot : Robot
        The anchors (their plane, eq. 8).
    ev : EllipseVectors
        The ellipse [m].

    Returns
    -------
    PlaneCoefficients
        Q_0, Q_s, Q_c [m] for the plane's upward unit normal.

    """
    n = robot.n_up  # the anchor plane's upward normal (a, b, c of eq. 9, up to scale)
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

    Returns
    -------
    CableCoefficients
        C_{i,a} ... E_{i,c} of eq. (22), lambda_i of eq. (4) and alpha_i, beta_i, gamma_i
        of eq. (25), in the frame-free signs of the module docstring.

    """
    _, j, k = CYCLIC[i]
    s, g = robot.sigma, robot.gravity
    c = ev.center
    aj, ak = robot.a[j], robot.a[k]
    v_cj = (aj[0] - c[0], aj[1] - c[1], aj[2] - c[2])  # v_Cj = a_j - p_C, eq. (2)
    v_ck = (ak[0] - c[0], ak[1] - c[1], ak[2] - c[2])  # v_Ck, eq. (2)
    nu = cross(v_cj, v_ck)
    lam = (s * nu[0], s * nu[1], s * nu[2])  # lambda_i, eq. (4), oriented z up
    p_dc, p_ds = ev.p_dc, ev.p_ds  # p_{d,c}, p_{d,s}, eq. (22)
    v_jk = robot.b[i]  # v_jk = a_k - a_j, eq. (3)
    lam_dc = dot(lam, p_dc)
    lam_ds = dot(lam, p_ds)
    c_a, d_a = lam_dc, -lam_ds  # C_{i,a}, D_{i,a}, eq. (22)
    c_v, d_v = -lam_ds, -lam_dc  # C_{i,v} = D_{i,a}, D_{i,v} = -C_{i,a}, eq. (22)
    # C_{i,c}, D_{i,c} of eq. (22) with gravity (0, 0, -g): g . (v_jk x p_d) reduces to
    # -g (v_jk x p_d)_z
    c_c = s * g * (v_jk[0] * p_ds[1] - v_jk[1] * p_ds[0])
    d_c = s * g * (v_jk[0] * p_dc[1] - v_jk[1] * p_dc[0])
    e_a = s * dot(v_jk, cross(p_ds, p_dc))  # E_{i,a}, n_e = p_{d,s} x p_{d,c}, eq. (22)
    e_c = g * lam[2]  # E_{i,c} = g lambda_zi, eq. (22)
    alpha = c_v * c_v + d_v * d_v  # alpha_i, eq. (25)
    beta = c_c * c_v + d_c * d_v  # beta_i, eq. (25)
    gamma = c_c * c_c + d_c * d_c - e_c * e_c  # gamma_i, eq. (25)
    return CableCoefficients(lam, c_a, d_a, c_v, d_v, c_c, d_c, e_a, e_c, alpha, beta, gamma)


def cables(robot: Robot, ev: EllipseVectors) -> tuple:
    """
    Return the eq. (22) and eq. (25) coefficients of the three cables.

    Parameters
    ----------
    robot : Robot
        The anchors and gravity.
    ev : EllipseVectors
        The ellipse.

    Returns
    -------
    tuple of CableCoefficients
        Three, in anchor order.

    """
    return tuple(cable(robot, ev, i) for i in range(3))


def dot(u: tuple, v: tuple) -> Any:
    """Return the dot product of two 3-tuples (floats or (N,) arrays)."""
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def cross(u: tuple, v: tuple) -> tuple:
    """Return the cross product of two 3-tuples (floats or (N,) arrays)."""
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
