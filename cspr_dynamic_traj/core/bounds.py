"""
The paper's sufficient transition durations (eqs. 31, 34-43, 44-52), extended to a preload.

Each bound is a certificate that needs no sampling: every duration at or above it keeps
``mu_i`` above its lower bound for every cable, so the tensions stay positive. The extension
certifies ``tension_min > 0`` too. By Cramer's rule ``tau_i = m rho_i mu_i / |D(p)|``, so
``tau_i >= t`` iff ``mu_i >= t h_i(p)`` with ``h_i = |D(p)| / (m rho_i)``, and
``|D(p)| = N depth(p)`` (N twice the anchor triangle's area, depth the distance below the
anchor plane). So ``h_i = (N / m) cos(theta_i)``, theta_i the angle between cable i and the
plane's normal: at most N / m, and less where every point of the motion sees the anchor
from a slant. The bounds subtract ``t H_i``, an upper bound of ``t h_i`` over the motion,
from the paper's lower bound of ``mu_i``.

The certificate is infinite (no finite duration is certified) where the paper's own
margin of the target motion does not exceed ``t H_i``: at the ends of the range under the
preload, and in a band next to them that is wider the more the cable angles vary over the
ellipse (``H_i`` takes the steepest angle, the paper's margin the lowest ``mu_i``, at two
different points). It never certifies ``tension_max``, ``cable_speed_max`` or
``accel_max``: those are verified by the dense solve only.
"""

import math
from typing import Any, List, NamedTuple, Tuple

import numpy as np

from . import coefficients as co
from .feasibility import semi_major
from .laws import get_frequency_law, get_law
from .robot import Robot


def preload_factor(robot: Robot, ev: co.EllipseVectors, s_max: float, i: int,
                   centers: tuple) -> float:
    """
    Return H_i, an upper bound of |D(p)| / (m rho_i) over the motion [m^2/kg].

    Beyond the paper: ``tau_i = m rho_i mu_i / |D(p)|`` (eq. 13 with Cramer's rule), so
    ``tau_i >= t`` wherever ``mu_i >= t H_i``; the bounds subtract ``tension_min H_i`` from
    the paper's lower bound of mu_i (module docstring).

    Parameters
    ----------
    robot : Robot
        The robot: anchors, mass, gravity and limits (H_i = 0 when tension_min = 0).
    ev : EllipseVectors
        The ellipse shape p_dc, p_ds [m] (its centre is ignored; ``centers`` gives them).
    s_max : float
        The largest scale of the shape during the motion (1 on the ellipse itself).
    i : int
        The cable, 0..2.
    centers : tuple of arrays of shape (3,)
        The centre [m] at the start and, for a shift, at the end (the motion sweeps
        between).

    Returns
    -------
    float
        H_i [m^2/kg] = ``(N / m) cos(theta_max)``, N = ``robot.normal_norm``, with
        ``cos(theta) = depth / rho_i`` bounded over the filled ellipse by
        ``1 / sqrt(1 + (r / depth_max)^2)``, ``r`` the least distance within the anchor plane
        between the anchor and the motion's shadow; 0 without a preload.

    """
    if robot.limits.tension_min == 0.0:
        return 0.0
    n_up = np.array(robot.n_up) / robot.normal_norm  # the anchor plane's unit normal
    pl = co.plane(robot, ev)
    # depth_max [m]: the deepest centre below the plane (Q_0 of eq. 10 at each centre),
    # plus the shape's extent across the plane, sqrt(Q_s^2 + Q_c^2) at scale s_max
    depth_max = max(-co.plane(robot, co.EllipseVectors(tuple(c), ev.p_dc, ev.p_ds)).q0
                    for c in centers) + s_max * math.hypot(pl.qs, pl.qc)

    def flat(v: np.ndarray) -> np.ndarray:
        """Project onto the anchor plane."""
        return v - (v @ n_up) * n_up

    # the motion's shadow in the plane: the centres' segment widened by the shape's
    # projected semi-major axis; r [m] is the least distance from anchor i to it
    shadow = s_max * semi_major(flat(np.array(ev.p_dc)), flat(np.array(ev.p_ds)))
    anchor = flat(np.array(robot.a[i]))
    ends = [flat(np.asarray(c, dtype=float)) for c in (centers[0], centers[-1])]
    r = max(_point_segment_distance(anchor, ends[0], ends[1]) - shadow, 0.0)
    # cos(theta_max) = depth / rho_i at its largest: the nearest shadow point, deepest
    cos_theta_max = 1.0 / math.sqrt(1.0 + (r / depth_max) ** 2) if depth_max > 0.0 else 1.0
    return robot.normal_norm * cos_theta_max / robot.mass  # H_i = (N / m) cos(theta_max)


def _point_segment_distance(point: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance [m] from a point to the segment [a, b]."""
    ab = b - a
    length2 = float(ab @ ab)
    t = 0.0 if length2 == 0.0 else min(max(float((point - a) @ ab) / length2, 0.0), 1.0)
    return float(np.linalg.norm(point - (a + t * ab)))


def ramp_bound(robot: Robot, ev: co.EllipseVectors, omega: float, s0: float, s1: float,
               law_name: str) -> float:
    """
    Return a sufficient duration [s] for a scale change s0 -> s1 at constant omega.

    The variable-amplitude transition of Sec. 6.1, ``p = p_C + s(xi) p_d`` with
    ``s = s0 + (s1 - s0) U(xi)`` (eq. 32 for s0 = 0, s1 = 1): the lower bound
    ``mu_{i,LB}(T) = M_i(T) / T^2`` of eqs. (38)-(41), its root T_{i,max} (eq. 42) and the
    largest over the cables (eq. 43). The scale change ``delta = |s1 - s0|`` multiplies the
    W and V terms of eq. (34), the largest scale ``s_max`` the periodic term ``q_{i,U}``;
    a preload subtracts ``tension_min H_i`` (``preload_factor``) from mu_{i,T^2}.

    Parameters
    ----------
    robot : Robot
        The anchors, mass, gravity and limits (its tension_min is certified).
    ev : EllipseVectors
        The shape p_dc, p_ds [m] at scale 1 and its centre p_C [m], 3-tuples of floats.
    omega : float
        The constant frequency omega [rad/s] (psi = omega t).
    s0, s1 : float
        Scale at the start and the end, >= 0 (0 is rest: a ramp-up or ramp-down).
    law_name : str
        The amplitude law U(xi) (``laws.get_law``): its extrema V_e, W_e and (UV)_e
        enter eqs. (38)-(41).

    Returns
    -------
    float
        ``max_i T_{i,max}`` [s] of eqs. (42)-(43); ``math.inf`` where some mu_{i,T^2} is not
        positive (omega at an end of the range, or the preload's share too large).

    Raises
    ------
    UnknownLawError
        When law_name is not a registered law.

    """
    law = get_law(law_name)
    w_e, v_e = law.w_e, law.v_e  # W_e = max |W|, V_e = max |V| of the law (before eq. 38)
    # The scale is s0 + (s1 - s0) U: the paper's U (eq. 32) times delta, from s0.
    delta, s_max = abs(s1 - s0), max(s0, s1)
    to_rest = s0 == 0.0 or s1 == 0.0
    # (UV)_e (before eq. 38) of the scale s and its rate: delta^2 (UV)_e to or from rest,
    # else at most s_max delta V_e
    uv_e = law.uv_e * delta * delta if to_rest else s_max * delta * law.v_e
    w = omega * omega  # w = omega^2 (Sec. 4)
    t_bound = 0.0  # max_i T_{i,max}, eq. (43)
    for i, c in enumerate(co.cables(robot, ev)):
        phi_norm = math.hypot(c.c_a, c.d_a)  # ||Phi_i|| = sqrt(C_{i,a}^2 + D_{i,a}^2), eq. (37)
        q_w_e = phi_norm  # q_{i,W,e} = max |q_{i,W}| = ||Phi_i||, eq. (36)
        q_uv = 2.0 * omega * c.e_a  # q_{i,UV} = 2 omega E_{i,a}, eq. (35)
        h_i = preload_factor(robot, ev, s_max, i, (np.array(ev.center),))  # H_i
        c_i = c.c_v * w + c.c_c  # C_i at psi_dot = omega, psi_ddot = 0, eq. (21)
        d_i = c.d_v * w + c.d_c  # D_i alike, eq. (21)
        q_u_min = -math.hypot(c_i, d_i)  # q_{i,U,min} = -sqrt(C_i^2 + D_i^2) (after eq. 35)
        # mu_{i,0,LB} = q_{i,U,min} U_max + E_i (after eq. 35), U_max = s_max: eq. (23)'s
        # mu_{i,2} at the largest scale
        mu_0_lb = c.e_c + s_max * q_u_min
        # mu_{i,T^2} = mu_{i,0,LB} (eq. 41), less the preload's share tension_min H_i
        mu_t2 = mu_0_lb - robot.limits.tension_min * h_i
        mu_c = -delta * q_w_e * w_e  # mu_{i,c} = -q_{i,W,e} W_e, eq. (41)
        # mu_{i,T} = -q_{i,V,e} V_e with q_{i,V,e} = 2 omega ||Phi_i|| (eq. 36), plus
        # q_{i,UV} (UV)_e where the UV term is negative (eqs. 38, 41)
        mu_t = -delta * 2.0 * omega * phi_norm * v_e
        if q_uv * (s1 - s0) < 0.0:
            mu_t -= abs(q_uv) * uv_e
        if not mu_t2 > 0.0:
            return math.inf
        # T_{i,max} = (-mu_{i,T} + sqrt(mu_{i,T}^2 - 4 mu_{i,T^2} mu_{i,c})) / (2 mu_{i,T^2}),
        # eq. (42)
        t_i_max = (-mu_t + math.sqrt(mu_t * mu_t - 4.0 * mu_t2 * mu_c)) / (2 * mu_t2)
        t_bound = max(t_bound, t_i_max)
    return t_bound  # eq. (43)


def shift_bound(robot: Robot, ev_s: co.EllipseVectors, center_f: np.ndarray, omega: float,
                law_name: str) -> float:
    """
    Return a sufficient duration [s] for a centre shift at constant omega.

    The variable-centre transition of Sec. 6.2, ``p = p_{C,s} + U(xi) p_sf + p_d`` (eq. 44):
    the lower bound ``mu_{i,LB}(T) = M_i(T) / T^2`` of eqs. (47)-(51), its root T_{i,max}
    (eq. 52) and the largest over the cables (eq. 43). A preload subtracts
    ``tension_min H_i`` (``preload_factor``, over the swept centres) from mu_{i,T^2}.

    Parameters
    ----------
    robot : Robot
        The anchors, mass, gravity and limits (its tension_min is certified).
    ev_s : EllipseVectors
        The start ellipse Gamma_s: centre p_{C,s} and shape p_dc, p_ds [m], 3-tuples.
    center_f : array of shape (3,)
        The target centre p_{C,f} [m].
    omega : float
        The constant frequency omega [rad/s].
    law_name : str
        The centre law U(xi) (``laws.get_law``): its W_min, W_max enter eq. (47).

    Returns
    -------
    float
        ``max_i T_{i,max}`` [s], T_{i,max} = sqrt(-mu_{i,c} / mu_{i,T^2}) of eq. (52);
        ``math.inf`` where some mu_{i,T^2} is not positive (omega at an end of either
        range, or the preload's share too large).

    Raises
    ------
    UnknownLawError
        When law_name is not a registered law.

    """
    law = get_law(law_name)
    c_s = np.array(ev_s.center)  # p_{C,s}
    p_sf = tuple(center_f - c_s)  # p_sf = p_{C,f} - p_{C,s}, eq. (44)
    ev_f = co.EllipseVectors(tuple(center_f), ev_s.p_dc, ev_s.p_ds)  # Gamma_f
    w, s = omega * omega, robot.sigma  # w = omega^2 (Sec. 4); sigma orients lambda_i
    t_bound = 0.0  # max_i T_{i,max}, eq. (43)
    for i, (cs, cf) in enumerate(zip(co.cables(robot, ev_s), co.cables(robot, ev_f))):
        v_jk = robot.b[i]  # v_jk = a_k - a_j for cyclic (i, j, k), eq. (3)
        # q_{i,sf} = C_{i,sf} cos + D_{i,sf} sin + E_{i,sf} (eq. 48), in the frame-free signs
        # of coefficients.py (z up, sigma orienting lambda_i)
        c_sf = s * co.dot(co.cross(v_jk, ev_s.p_ds), p_sf)  # C_{i,sf}, eq. (48)
        d_sf = s * co.dot(co.cross(v_jk, ev_s.p_dc), p_sf)  # D_{i,sf}, eq. (48)
        e_sf = co.dot(cs.lam, p_sf)  # E_{i,sf}, eq. (48), lambda_{i,s} of eq. (46)
        radius = math.hypot(c_sf, d_sf)  # sqrt(C_{i,sf}^2 + D_{i,sf}^2)
        q_sf_max, q_sf_min = e_sf + radius, e_sf - radius  # max, min {q_{i,sf}}, eq. (49)
        # mu_{i,c} = min {W q_{i,sf}} >= min {W_min max q_{i,sf}, W_max min q_{i,sf}}
        # (eqs. 47, 51), and never above 0
        mu_c = min(law.w_min * q_sf_max, law.w_max * q_sf_min, 0.0)
        # mu_{i,2,s}, mu_{i,2,f}: eq. (23) on Gamma_s and Gamma_f, with C_i, D_i of eq. (21)
        # at psi_dot = omega, psi_ddot = 0
        mu_2_s, mu_2_f = [c.e_c - math.hypot(c.c_v * w + c.c_c, c.d_v * w + c.d_c)
                          for c in (cs, cf)]
        h_i = preload_factor(robot, ev_s, 1.0, i, (c_s, np.asarray(center_f)))  # H_i
        # mu_{i,T^2} = min {mu_{i,2,s}, mu_{i,2,f}} (eq. 51), less the preload's share
        mu_t2 = min(mu_2_s, mu_2_f) - robot.limits.tension_min * h_i
        if not mu_t2 > 0.0:
            return math.inf
        t_i_max = math.sqrt(-mu_c / mu_t2)  # T_{i,max} = sqrt(-mu_{i,c} / mu_{i,T^2}), eq. (52)
        t_bound = max(t_bound, t_i_max)
    return t_bound  # eq. (43) with eq. (52)


def psi_ddot_max(robot: Robot, ev: co.EllipseVectors, omega_i: float, omega_f: float) -> float:
    """
    Return psi_ddot_max of eq. (31): the largest |psi_ddot| keeping R_psi in every Omega_i.

    The corners (psi_ddot, w_I) and (psi_ddot, w_F) of the rectangle R_psi (Sec. 5, Fig. 4)
    must lie in the three regions Omega_i (``omega_regions`` with the preload).

    Parameters
    ----------
    robot : Robot
        The robot: anchors, mass, gravity and limits (its tension_min is certified).
    ev : EllipseVectors
        The ellipse the frequency changes on: centre, p_dc, p_ds [m], 3-tuples.
    omega_i, omega_f : float
        The frequencies [rad/s] before and after: R_psi spans w = omega^2 between them.

    Returns
    -------
    float
        psi_ddot_max [rad/s^2]: the least of the boundary points
        (psi_ddot_{I,dOmega_i}, w_I) and (psi_ddot_{F,dOmega_i}, w_F) of eq. (31), each
        region's ``half_width``; 0 when a cable's E_{i,c} does not exceed the preload's
        share (no psi_ddot is certified).

    """
    limit = math.inf  # the min over the boundary points of eq. (31)
    for region in omega_regions(robot, ev, preload=True):
        if not region.e_c > 0.0:
            return 0.0
        for omega in (omega_i, omega_f):  # the corners at w_I = omega_I^2, w_F = omega_F^2
            limit = min(limit, region.half_width(omega * omega))
    return limit


class OmegaRegion(NamedTuple):
    """
    One cable's Omega_i (Sec. 5, Fig. 4): where mu_i > 0 at every psi, in (psi_ddot, w).

    With ``w = psi_dot^2``, ``C_i = C_{i,a} psi_ddot + C_{i,v} w + C_{i,c}``, ``D_i`` alike
    and ``E_i = E_{i,a} psi_ddot + E_{i,c}`` (eq. 21), eq. (30) ``E_i > sqrt(C_i^2 + D_i^2)``
    holds where ``E_i > 0`` and ``F_i = E_i^2 - C_i^2 - D_i^2 > 0``, a quadratic in
    psi_ddot: ``F_i = a_2 psi_ddot^2 + a_1 psi_ddot + a_0(w)`` (``terms``), with
    ``a_2 = -gamma_{i,psi_ddot}`` (App. B), ``a_0 = -(alpha_i w^2 + 2 beta_i w + gamma_i)``
    (eq. 25) and, by eq. (57), ``a_1 = 0``: the paper's ellipse
    ``alpha_i w^2 + 2 beta_i w + gamma_i' <= 0``, symmetric about the w axis. Certifying a
    preload replaces E_{i,c} by ``e_c = E_{i,c} - tension_min H_i`` (``preload_factor``);
    ``a_1`` is then ``2 E_{i,a} (e_c - E_{i,c})`` and the region leans.

    Attributes
    ----------
    cable : CableCoefficients
        The eq. (22) coefficients of the cable on the ellipse.
    e_c : float
        E_{i,c} of eq. (22), less the preload's share when one is certified.

    """

    cable: co.CableCoefficients
    e_c: float

    @property
    def gamma(self) -> float:
        """gamma_i of eq. (25) [m^6/s^4], with e_c for E_{i,c}."""
        c = self.cable
        return c.c_c * c.c_c + c.d_c * c.d_c - self.e_c * self.e_c

    @property
    def gamma_psi_ddot(self) -> float:
        """gamma_{i,psi_ddot} = C_{i,a}^2 + D_{i,a}^2 - E_{i,a}^2 [m^6] (Sec. 5, eq. 59)."""
        c = self.cable
        return c.c_a * c.c_a + c.d_a * c.d_a - c.e_a * c.e_a

    @property
    def bounded(self) -> bool:
        """Whether Omega_i is an ellipse crossing psi_ddot = 0 (App. B, eq. 60; C in the SEW)."""
        alpha, beta = self.cable.alpha, self.cable.beta  # eq. (25)
        return alpha > 0.0 and self.gamma_psi_ddot > 0.0 and beta ** 2 > alpha * self.gamma

    def terms(self, w: Any) -> tuple:
        """
        Return a_2, a_1, a_0 of F_i = a_2 psi_ddot^2 + a_1 psi_ddot + a_0 at w (Sec. 5).

        Parameters
        ----------
        w : float or array
            w = psi_dot^2 [rad^2/s^2].

        Returns
        -------
        (float, float, float)
            a_2 = -gamma_{i,psi_ddot}, a_1, a_0 (arrays like w for a_1, a_0), so that
            ``F_i = E_i^2 - C_i^2 - D_i^2`` with C_i, D_i, E_i of eq. (21).

        """
        c, e_c = self.cable, self.e_c
        c0, d0 = c.c_v * w + c.c_c, c.d_v * w + c.d_c  # C_i, D_i at psi_ddot = 0 (eq. 21)
        a2 = c.e_a * c.e_a - c.c_a * c.c_a - c.d_a * c.d_a
        a1 = 2.0 * (c.e_a * e_c - c.c_a * c0 - c.d_a * d0)
        a0 = e_c * e_c - c0 * c0 - d0 * d0
        return a2, a1, a0

    def value(self, x: Any, w: Any) -> Any:
        """
        Return -F_i at (psi_ddot, w): <= 0 inside Omega_i (Sec. 5, Fig. 4).

        Parameters
        ----------
        x : float or array
            psi_ddot [rad/s^2].
        w : float or array
            w = psi_dot^2 [rad^2/s^2]; broadcast against x.

        Returns
        -------
        array
            ``alpha_i w^2 + 2 beta_i w + gamma_i'`` where the region is the paper's.

        """
        a2, a1, a0 = self.terms(np.asarray(w, dtype=float))
        x = np.asarray(x, dtype=float)
        return -(a2 * x * x + a1 * x + a0)

    def half_width(self, w: Any) -> Any:
        """
        Return how far psi_ddot [rad/s^2] may go from 0 at w and stay inside Omega_i.

        The nearer root of F_i (eq. 31's boundary points, the squares and circles of Fig. 4)
        and, where E_{i,a} != 0, ``e_c / |E_{i,a}|`` (E_i > 0, eqs. 62-63); 0 where (0, w)
        is outside.

        Parameters
        ----------
        w : float or array
            w = psi_dot^2 [rad^2/s^2].

        Returns
        -------
        float or array
            |psi_ddot| limit [rad/s^2], an array like w for an array.

        """
        if isinstance(w, float) or np.ndim(w) == 0:
            return self._half_width(float(w))
        return np.vectorize(self._half_width, otypes=[float])(w)

    def _half_width(self, w: float) -> float:
        """Return half_width at one w."""
        # |psi_ddot_{i,l}| = E_{i,c} / |E_{i,a}| (eq. 63): E_i > 0 within it (eq. 62)
        psi_ddot_l = self.e_c / abs(self.cable.e_a) if self.cable.e_a != 0.0 else math.inf
        a2, a1, a0 = self.terms(w)
        if not a0 > 0.0:
            return 0.0
        if a2 >= 0.0:
            if a2 == 0.0 and a1 != 0.0:
                return min(psi_ddot_l, abs(a0 / a1))
            disc = a1 * a1 - 4.0 * a2 * a0
            if a2 == 0.0 or disc < 0.0:
                return psi_ddot_l
            roots = [(-a1 - math.sqrt(disc)) / (2 * a2), (-a1 + math.sqrt(disc)) / (2 * a2)]
            return min(psi_ddot_l, min(abs(r) for r in roots))
        disc = math.sqrt(a1 * a1 - 4.0 * a2 * a0)
        return min(psi_ddot_l, abs((-a1 - disc) / (2 * a2)), abs((-a1 + disc) / (2 * a2)))

    def outline(self, n: int = 400) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return the boundary of a bounded, symmetric Omega_i as a closed polygon (Fig. 4).

        Parameters
        ----------
        n : int
            Points per half (psi_ddot >= 0 and <= 0), spaced densest near w_{i,min}, w_{i,max}.

        Returns
        -------
        (array, array), each of shape (2 n,)
            psi_ddot [rad/s^2] and w = psi_dot^2 [rad^2/s^2].

        """
        alpha, beta = self.cable.alpha, self.cable.beta  # eq. (25)
        root = math.sqrt(beta ** 2 - alpha * self.gamma)  # sqrt(Delta_i)
        # w_{i,min}, w_{i,max} of eq. (26)
        w_lo, w_hi = (-beta - root) / alpha, (-beta + root) / alpha
        w = w_lo + (w_hi - w_lo) * 0.5 * (1.0 - np.cos(np.linspace(0.0, math.pi, n)))
        x = self.half_width(w)
        return np.concatenate([x, -x[::-1]]), np.concatenate([w, w[::-1]])


def omega_regions(robot: Robot, ev: co.EllipseVectors, preload: bool = False) -> List[OmegaRegion]:
    """
    Return the three Omega_i of an ellipse (Sec. 5): tau_i > 0, or tau_i >= tension_min.

    Parameters
    ----------
    robot : Robot
        The robot: anchors, mass, gravity and limits.
    ev : EllipseVectors
        The ellipse (its centre and shape) the frequency changes on.
    preload : bool
        Certify the robot's tension_min (E_{i,c} less its share, ``preload_factor``);
        False gives the paper's regions (tensions > 0).

    Returns
    -------
    list of OmegaRegion
        One per cable, in anchor order.

    """
    out = []
    for i, c in enumerate(co.cables(robot, ev)):
        e_c = c.e_c
        if preload:
            h_i = preload_factor(robot, ev, 1.0, i, (np.array(ev.center),))  # H_i
            e_c = c.e_c - robot.limits.tension_min * h_i  # E_{i,c} less the preload's share
        out.append(OmegaRegion(c, e_c))
    return out


def frequency_bound(robot: Robot, ev: co.EllipseVectors, omega_i: float, omega_f: float,
                    law_name: str) -> float:
    """
    Return a sufficient duration [s] for omega_i -> omega_f along one ellipse (Sec. 5).

    Parameters
    ----------
    robot : Robot
        The robot: anchors, mass, gravity and limits.
    ev : EllipseVectors
        The ellipse the frequency changes on.
    omega_i, omega_f : float
        The frequencies omega_I and omega_F before and after [rad/s].
    law_name : str
        The frequency law U of psi_dot (its V_e = max |dU/dxi| sets the peak psi_ddot).

    Returns
    -------
    float
        ``T = |omega_f - omega_i| V_e / psi_ddot_max``: the law's peak psi_ddot,
        psi_ddot_e = |omega_f - omega_i| V_e / T, then equals eq. (31)'s limit, so R_psi
        lies in every Omega_i; inf where eq. (31) gives 0.

    Raises
    ------
    UnknownLawError
        When law_name is not a frequency law.

    """
    psi_ddot_limit = psi_ddot_max(robot, ev, omega_i, omega_f)  # eq. (31)
    if not psi_ddot_limit > 0.0:
        return math.inf
    v_e = get_frequency_law(law_name).v_e  # max |dU/dxi| of the law
    return abs(omega_f - omega_i) * v_e / psi_ddot_limit
