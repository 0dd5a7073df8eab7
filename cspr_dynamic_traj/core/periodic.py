"""
Periodic motion on an ellipse: plane and workspace conditions, omega_n, admissible range.

Closed forms of Secs. 2-4: the plane condition (eqs. 10-12), the static-workspace condition
(lambda_zi > 0), the natural frequency and virtual stiffnesses (eqs. 18-19), the per-cable
and overall admissible ranges (eqs. 24-27) with the degenerate alpha_i = 0 case (eq. 28).
``check_periodic`` handles one ellipse in plain float arithmetic (microseconds);
``check_batch`` runs the same coefficients vectorised over many ellipses.
"""

from dataclasses import dataclass, field
import math
from typing import Any, List, NamedTuple, Optional, Tuple

import numpy as np

from . import coefficients as co
from .ellipse import Ellipse
from .robot import Robot

# alpha_i below this fraction of |lambda_i|^2 |p_d|^2 is the degenerate case of eq. (28):
# the ellipse lies in the plane through C, A_j and A_k.
ALPHA_DEGENERATE = 1e-20
# The plane condition (eq. 12) is strict and M is singular where the ellipse touches the
# plane: a clearance below this fraction of the ellipse's reach below the plane (its centre's
# depth plus its extent across the plane) counts as touching. Rounding leaves about 1e-16.
PLANE_TOL = 1e-9

# Reason codes of the batch check.
OK, PLANE, WORKSPACE, EMPTY_RANGE, OMEGA_OUTSIDE = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class Reason:
    """
    Why a request is infeasible: the condition, the cable and by how much.

    Attributes
    ----------
    condition : str
        plane, static_workspace, range_empty, omega, omega_outside or limits.
    message : str
        One line with the numbers.
    cable : int, optional
        The cable (1..3) it concerns, if one.
    value : float, optional
        By how much (the condition's own unit: m, m^2, rad/s).

    """

    condition: str
    message: str
    cable: Optional[int] = None
    value: Optional[float] = None

    def to_dict(self) -> dict:
        """Plain-data form for reports."""
        return {'condition': self.condition, 'cable': self.cable, 'value': self.value,
                'message': self.message}


class CableRange(NamedTuple):
    """
    Admissible omega for one cable (eq. 26, cases A-C).

    Attributes
    ----------
    cable : int
        1..3.
    w_min, w_max : float
        The roots of alpha_i w^2 + 2 beta_i w + gamma_i (eq. 24) [rad^2/s^2].
    omega_min, omega_max : float or None
        sqrt(max(w_min, 0)) and sqrt(w_max) [rad/s]; None when empty.
    degenerate : bool
        alpha_i = 0 (eq. 28): the ellipse lies in the plane through C, A_j and A_k.

    """

    cable: int
    w_min: float
    w_max: float
    omega_min: Optional[float]
    omega_max: Optional[float]
    degenerate: bool = False

    @property
    def empty(self) -> bool:
        """Whether no omega keeps this cable taut."""
        return self.omega_max is None

    def to_dict(self) -> dict:
        """Plain-data form for reports."""
        return {'cable': self.cable, 'omega_min': self.omega_min, 'omega_max': self.omega_max,
                'degenerate': self.degenerate}


@dataclass
class PeriodicCheck:
    """
    The result of checking one ellipse for periodic motion (Secs. 2-4).

    Attributes
    ----------
    robot, ellipse, omega
        What was checked (omega [rad/s] or None).
    below_plane : bool
        Eq. (12): the ellipse is strictly below the anchor plane.
    plane_clearance : float
        Its least distance below the plane [m] (negative above).
    lambda_z : (float, float, float)
        lambda_zi of eq. (4) at the centre [m^2] (all > 0: the centre is in the SEW).
    in_workspace : bool
        The centre is in the static equilibrium workspace (Sec. 3).
    omega_n : float or None
        The natural frequency [rad/s] (eq. 19).
    stiffness : (float, float, float) or None
        The virtual stiffnesses k_i [N/m] (eq. 18).
    cables : tuple of CableRange
        Each cable's range (eq. 26).
    omega_min, omega_max : float or None
        The overall range [rad/s] (eq. 27); None when empty.
    coefficients : tuple of CableCoefficients
        The eq. (22) coefficients of each cable.
    reasons : list of Reason
        Why it is infeasible (empty: feasible).

    """

    robot: Robot
    ellipse: Ellipse
    omega: Optional[float]
    below_plane: bool
    plane_clearance: float
    lambda_z: Tuple[float, float, float]
    in_workspace: bool
    omega_n: Optional[float]
    stiffness: Optional[Tuple[float, float, float]]
    cables: Tuple[CableRange, ...]
    omega_min: Optional[float]
    omega_max: Optional[float]
    coefficients: tuple
    reasons: List[Reason] = field(default_factory=list)

    @property
    def range_ok(self) -> bool:
        """Whether some omega is admissible."""
        return self.omega_max is not None

    @property
    def feasible(self) -> bool:
        """Feasible at the given omega, or for some omega when none is given."""
        return not self.reasons

    def mu_min(self, omega: float) -> Tuple[float, int, float]:
        """
        Return the closed-form minimum of mu_i over a period at omega (eq. 23).

        Parameters
        ----------
        omega : float
            The constant frequency [rad/s] (psi = omega t).

        Returns
        -------
        (float, int, float)
            The least mu_{i,2} over the cables [m^3/s^2] (tau_i = m rho_i mu_i / |D(p)|),
            its cable (1..3) and the phase psi [rad] in [0, 2 pi) where it is reached.

        """
        w = omega * omega  # w = omega^2 (Sec. 4)
        best = (math.inf, 0, 0.0)
        for i, c in enumerate(self.coefficients):
            c_i = c.c_v * w + c.c_c  # C_i at psi_dot = omega, psi_ddot = 0, eq. (21)
            d_i = c.d_v * w + c.d_c  # D_i, eq. (21)
            mu_i2 = c.e_c - math.hypot(c_i, d_i)  # mu_{i,2} = E_i - sqrt(C_i^2 + D_i^2), eq. (23)
            if mu_i2 < best[0]:
                best = (mu_i2, i + 1, math.atan2(-d_i, -c_i) % (2.0 * math.pi))
        return best

    def to_dict(self) -> dict:
        """Plain-data form for reports (JSON/YAML)."""
        return {
            'feasible': self.feasible,
            'omega': self.omega,
            'omega_n': self.omega_n,
            'omega_min': self.omega_min,
            'omega_max': self.omega_max,
            'below_plane': self.below_plane,
            'plane_clearance': self.plane_clearance,
            'in_static_workspace': self.in_workspace,
            'lambda_z': list(self.lambda_z),
            'stiffness': None if self.stiffness is None else list(self.stiffness),
            'cables': [c.to_dict() for c in self.cables],
            'reasons': [r.to_dict() for r in self.reasons],
        }


def check_periodic(robot: Robot, ellipse: Ellipse, omega: Optional[float] = None) \
        -> PeriodicCheck:
    """
    Check an ellipse for periodic motion (Secs. 2-4), optionally at a given omega.

    Parameters
    ----------
    robot : Robot
        The anchors, mass and gravity (the paper's ideal robot: limits are ``full_check``'s).
    ellipse : Ellipse
        The ellipse (eq. 1).
    omega : float, optional
        A frequency [rad/s] to check at (eq. 27's omega_min <= omega <= omega_max).

    Returns
    -------
    PeriodicCheck
        The plane (eqs. 10-12) and workspace conditions, omega_n (eqs. 18-19), the range
        per cable and overall (eqs. 24-28), and the reasons it is infeasible. In plain float
        arithmetic: microseconds.

    """
    ev = co.vectors_from_sinusoid(ellipse.center, ellipse.amplitude, ellipse.phase,
                                  math.sin, math.cos)
    pl = co.plane(robot, ev)  # Q_0, Q_s, Q_c, eq. (11)
    across = math.hypot(pl.qs, pl.qc)  # sqrt(Q_s^2 + Q_c^2)
    clearance = -pl.q0 - across  # > 0 iff eq. (12) holds with Q_0 < 0
    below = pl.q0 < 0.0 and clearance > PLANE_TOL * (across - pl.q0)
    coefs = co.cables(robot, ev)
    lam_z = (coefs[0].lam[2], coefs[1].lam[2], coefs[2].lam[2])  # lambda_zi, eq. (4)
    in_sew = pl.q0 < 0.0 and min(lam_z) > 0.0
    omega_n, stiffness = _natural(robot, pl.q0, lam_z)
    reasons: List[Reason] = []
    if not below:
        reasons.append(_plane_reason(clearance, across - pl.q0, omega_n))
    if not in_sew:
        reasons.extend(_workspace_reasons(robot, lam_z, pl.q0))
    ranges: Tuple[CableRange, ...] = ()
    lo = hi = None
    if not reasons:
        ranges = tuple(_cable_range(i, c, ev) for i, c in enumerate(coefs))
        lo, hi, why = _overall(ranges)
        reasons.extend(why)
    check = PeriodicCheck(robot, ellipse, omega, below, clearance, lam_z, in_sew, omega_n,
                          stiffness, ranges, lo, hi, coefs, reasons)
    if omega is not None and not reasons:
        _check_omega(check, omega)
    return check


def natural_frequency(robot: Robot, center: Any) -> Tuple[float, Tuple[float, ...]]:
    """
    Return omega_n [rad/s] and the virtual stiffnesses k_i [N/m] at a centre (eqs. 18-19).

    Parameters
    ----------
    robot : Robot
        The anchors, mass and gravity.
    center : array_like, shape (3,)
        A point below the anchor plane [m].

    Returns
    -------
    (float, (float, float, float))
        omega_n [rad/s] (eq. 19) and k_1, k_2, k_3 [N/m] (eq. 18), each k_i > 0 iff the
        centre is in the static workspace.

    Raises
    ------
    ValueError
        When the centre is not below the anchor plane.

    """
    ellipse_free = co.EllipseVectors(tuple(float(x) for x in center), (0.0,) * 3, (0.0,) * 3)
    q0 = co.plane(robot, ellipse_free).q0
    lam_z = tuple(co.cable(robot, ellipse_free, i).lam[2] for i in range(3))
    omega_n, k = _natural(robot, q0, lam_z)
    if omega_n is None:
        raise ValueError('natural frequency undefined: the centre is not below the anchor plane')
    return omega_n, k


def _natural(robot: Robot, q0: float, lam_z: tuple) -> Tuple[Optional[float], Optional[tuple]]:
    """Return omega_n and k_i of eqs. (18)-(19), frame-free: k_i = m g lambda_zi / |D(C)|."""
    if q0 >= 0.0:
        return None, None
    det_c = robot.normal_norm * -q0  # |D(C)| = -N Q_0, N twice the anchor triangle's area
    k = tuple(robot.mass * robot.gravity * lz / det_c for lz in lam_z)  # k_i, eq. (18)
    return math.sqrt(sum(k) / robot.mass), k


def _plane_reason(clearance: float, reach: float, omega_n: Optional[float]) -> Reason:
    """Return the Reason eq. (12) fails: clearance [m] below the plane, reach [m] its scale."""
    if clearance >= 0.0:
        text = (f'the ellipse touches the anchor plane (clearance {clearance:.3g} m, within '
                f'{PLANE_TOL:g} of its reach {reach:.6g} m below the plane; eq. 12 requires '
                'it strictly below)')
    else:
        text = (f'the ellipse reaches {-clearance:.6g} m above the anchor plane '
                f'(eq. 12 requires it strictly below)')
    if omega_n is not None:
        text += (f'; only omega_n = {omega_n:.6g} rad/s would keep finite tensions, '
                 'with zero margin')
    return Reason('plane', text, None, clearance)


def _workspace_reasons(robot: Robot, lam_z: tuple, q0: float) -> List[Reason]:
    """Return why the centre is outside the SEW: Q_0 >= 0, or each lambda_zi <= 0 (Sec. 3)."""
    if q0 >= 0.0:
        return [Reason('static_workspace', f'the centre is {q0:.6g} m above the anchor plane, '
                       'outside the static workspace', None, -q0)]
    out = []
    for i, lz in enumerate(lam_z):
        if lz <= 0.0:
            b = robot.b[i]
            distance = lz / math.hypot(b[0], b[1])
            _, j, k = co.CYCLIC[i]
            out.append(Reason('static_workspace',
                              f"the centre projects {-distance:.6g} m outside the anchors' "
                              f'triangle beyond edge A{j + 1}-A{k + 1} (lambda_z{i + 1} = '
                              f'{lz:.6g} m^2 <= 0): cable {i + 1} cannot stay taut',
                              i + 1, distance))
    return out


def _cable_range(i: int, c: co.CableCoefficients, ev: co.EllipseVectors) -> CableRange:
    """Roots of alpha w^2 + 2 beta w + gamma (eq. 26), numerically stable, and cases A-C."""
    lam2 = co.dot(c.lam, c.lam)
    size2 = co.dot(ev.p_dc, ev.p_dc) + co.dot(ev.p_ds, ev.p_ds)
    if c.alpha <= ALPHA_DEGENERATE * lam2 * size2:  # alpha_i = 0, eq. (28): gamma_i < 0 decides
        if c.gamma < 0.0:
            return CableRange(i + 1, -math.inf, math.inf, 0.0, math.inf, True)
        return CableRange(i + 1, math.nan, math.nan, None, None, True)
    delta_i = c.beta * c.beta - c.alpha * c.gamma  # Delta_i = beta_i^2 - alpha_i gamma_i
    if delta_i < 0.0:  # case (c): no solution
        return CableRange(i + 1, math.nan, math.nan, None, None)
    root = math.sqrt(delta_i)
    # w_{i,min}, w_{i,max} of eq. (26), the one with cancellation taken from the product
    # of the roots, gamma_i / alpha_i
    if c.beta >= 0.0:
        q = -(c.beta + root)
        w_min, w_max = q / c.alpha, (c.gamma / q if q != 0.0 else 0.0)
    else:
        q = root - c.beta
        w_min, w_max = c.gamma / q, q / c.alpha
    if w_max <= 0.0:  # case (A)
        return CableRange(i + 1, w_min, w_max, None, None)
    return CableRange(i + 1, w_min, w_max, math.sqrt(max(w_min, 0.0)), math.sqrt(w_max))


def _overall(ranges: Tuple[CableRange, ...]) -> Tuple[Optional[float], Optional[float], list]:
    """Return omega_min, omega_max of eq. (27) (the cables' intersection), or why empty."""
    empty = [r for r in ranges if r.empty]
    if empty:
        return None, None, [Reason('range_empty', f'no frequency keeps cable {r.cable} taut '
                                   '(eq. 24 has no positive solution)', r.cable)
                            for r in empty]
    low = max(ranges, key=lambda r: r.omega_min)
    high = min(ranges, key=lambda r: r.omega_max)
    if low.omega_min > high.omega_max:
        return None, None, [Reason('range_empty', f'cable {low.cable} needs omega >= '
                                   f'{low.omega_min:.6g} rad/s but cable {high.cable} needs '
                                   f'omega <= {high.omega_max:.6g} rad/s', low.cable,
                                   low.omega_min - high.omega_max)]
    return low.omega_min, high.omega_max, []


def _check_omega(check: PeriodicCheck, omega: float) -> None:
    """Append to check.reasons why omega [rad/s] is not in [omega_min, omega_max] (eq. 27)."""
    if not (omega > 0.0 and math.isfinite(omega)):
        check.reasons.append(Reason('omega', f'omega {omega!r} rad/s is not a finite '
                                    'number > 0', None, omega))
        return
    lo, hi = check.omega_min, check.omega_max
    if lo <= omega <= hi:
        return
    value, cable, phase = check.mu_min(omega)
    check.reasons.append(Reason(
        'omega_outside', f'omega {omega:.6g} rad/s is outside the admissible range '
        f'[{lo:.6g}, {hi:.6g}] rad/s: cable {cable} would go slack near psi = {phase:.3f} rad',
        cable, omega - hi if omega > hi else omega - lo))


@dataclass
class BatchCheck:
    """
    Vectorised results for N ellipses, arrays of shape (N,): NaN where a frequency is undefined.

    Attributes
    ----------
    feasible : array of bool
        Feasible (at omega, when one was given).
    code : array of int8
        Why not: OK, PLANE, WORKSPACE, EMPTY_RANGE, OMEGA_OUTSIDE.
    omega_n, omega_min, omega_max : arrays of float
        As ``check_periodic`` [rad/s].

    """

    feasible: np.ndarray
    code: np.ndarray
    omega_n: np.ndarray
    omega_min: np.ndarray
    omega_max: np.ndarray


def check_batch(robot: Robot, center: Any, amplitude: Any, phase: Any,
                omega: Any = None, chunk: int = 16384) -> BatchCheck:
    """
    Return ``check_periodic`` of N ellipses at once, vectorised.

    Parameters
    ----------
    robot : Robot
        The anchors, mass and gravity.
    center, amplitude, phase : array_like, shape (N, 3)
        The ellipses in the form of eq. (1) [m, m, rad].
    omega : array_like, shape (N,) or scalar, optional
        Frequencies [rad/s] to check at.
    chunk : int
        Ellipses per vectorised pass (bounds the memory).

    Returns
    -------
    BatchCheck
        Arrays of shape (N,); omega_n, omega_min, omega_max [rad/s] (eqs. 19, 27).

    Raises
    ------
    ValueError
        When center, amplitude or phase is not of shape (N, 3).

    """
    center, amplitude, phase = (np.asarray(x, dtype=float) for x in (center, amplitude, phase))
    n = center.shape[0]
    if center.shape != (n, 3) or amplitude.shape != (n, 3) or phase.shape != (n, 3):
        raise ValueError('check_batch: center, amplitude and phase must have shape (N, 3), got '
                         f'{center.shape}, {amplitude.shape}, {phase.shape}')
    omegas = None if omega is None else np.broadcast_to(np.asarray(omega, dtype=float), (n,))
    nan = (np.full(n, np.nan) for _ in range(3))
    out = BatchCheck(np.zeros(n, bool), np.zeros(n, np.int8), *nan)
    for start in range(0, n, chunk):
        part = slice(start, min(start + chunk, n))
        _batch_chunk(robot, center[part], amplitude[part], phase[part],
                     None if omegas is None else omegas[part], out, part)
    return out


def _batch_chunk(robot: Robot, center: np.ndarray, amplitude: np.ndarray, phase: np.ndarray,
                 omega: Optional[np.ndarray], out: BatchCheck, part: slice) -> None:
    """Fill out[part] with check_batch's results for one chunk of ellipses."""
    ev = co.vectors_from_sinusoid(tuple(center.T), tuple(amplitude.T), tuple(phase.T),
                                  np.sin, np.cos)
    pl = co.plane(robot, ev)
    across = np.hypot(pl.qs, pl.qc)
    below = (pl.q0 < 0.0) & (-pl.q0 - across > PLANE_TOL * (across - pl.q0))
    coefs = co.cables(robot, ev)
    in_sew = (pl.q0 < 0.0) & np.all([c.lam[2] > 0.0 for c in coefs], axis=0)
    with np.errstate(divide='ignore', invalid='ignore'):
        det_c = robot.normal_norm * -pl.q0  # |D(C)|, as in _natural
        omega_n = np.sqrt(robot.gravity * sum(c.lam[2] for c in coefs) / det_c)
        omega_n = np.where(pl.q0 < 0.0, omega_n, np.nan)
        size2 = co.dot(ev.p_dc, ev.p_dc) + co.dot(ev.p_ds, ev.p_ds)
        lows, highs = zip(*(_batch_cable(c, size2) for c in coefs))
    w_lo = np.maximum(np.max(lows, axis=0), 0.0)
    w_hi = np.min(highs, axis=0)
    has_range = below & in_sew & (w_hi > 0.0) & (w_lo <= w_hi)
    code = np.where(~below, PLANE, np.where(~in_sew, WORKSPACE,
                                            np.where(has_range, OK, EMPTY_RANGE)))
    lo = np.where(has_range, np.sqrt(np.where(has_range, w_lo, 0.0)), np.nan)
    hi = np.where(has_range, np.sqrt(np.where(has_range, w_hi, 0.0)), np.nan)
    feasible = has_range
    if omega is not None:
        inside = (omega >= lo) & (omega <= hi)
        code = np.where(has_range & ~inside, OMEGA_OUTSIDE, code)
        feasible = has_range & inside
    out.feasible[part], out.code[part] = feasible, code
    out.omega_n[part], out.omega_min[part], out.omega_max[part] = omega_n, lo, hi


def _batch_cable(c: co.CableCoefficients, size2: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Vectorised eq. (26) with the stable roots; empty ranges give (inf, -inf)."""
    degenerate = c.alpha <= ALPHA_DEGENERATE * co.dot(c.lam, c.lam) * size2  # eq. (28)
    delta_i = c.beta * c.beta - c.alpha * c.gamma  # Delta_i
    root = np.sqrt(np.maximum(delta_i, 0.0))
    q = np.where(c.beta >= 0.0, -(c.beta + root), root - c.beta)
    first, second = q / c.alpha, c.gamma / q
    w_min = np.where(c.beta >= 0.0, first, second)
    w_max = np.where(c.beta >= 0.0, second, first)
    empty = (delta_i < 0.0) | ~(w_max > 0.0)
    w_min = np.where(empty, np.inf, w_min)
    w_max = np.where(empty, -np.inf, w_max)
    w_min = np.where(degenerate, np.where(c.gamma < 0.0, -np.inf, np.inf), w_min)
    w_max = np.where(degenerate, np.where(c.gamma < 0.0, np.inf, -np.inf), w_max)
    return w_min, w_max
