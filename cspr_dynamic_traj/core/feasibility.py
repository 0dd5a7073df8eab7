"""
Numerical feasibility beyond the paper: tension, cable-speed and acceleration limits.

No closed form exists once tensions must stay above a preload ``tension_min > 0`` or below
``tension_max``, or cable speeds below ``cable_speed_max``. But at a fixed point of the
ellipse the tensions are affine in ``w = omega^2`` (the acceleration is ``-w p_d``), so each
limit bounds ``w`` on one side and the feasible set is one interval of ``w``: its ends are
extrema over psi of smooth functions, found on a grid and refined by zooming. The
acceleration limit has a closed form: ``|p_ddot| = w |p_d(psi)|`` is largest on the major
semi-axis, so ``w <= accel_max / A``.

The functions here take ``robot`` (anchors, mass, gravity and the limits) and ``ellipse``
(the ``Ellipse`` of eq. 1, in periodic motion at constant omega).
"""

from dataclasses import dataclass
import math
from typing import Any, Callable, Optional, Tuple

import numpy as np

from .dynamics import cable_lengths
from .ellipse import Ellipse
from .robot import Robot

GRID = 512
# The margin of a hold: samples per revolution, each extreme sharpened by a parabola (the
# neglected term is of the order of (2 pi / HOLD_GRID)^4 of the tension's curvature).
HOLD_GRID = 360
HOLD_MEMO = 512
_HOLDS: dict = {}
ZOOM_POINTS = 33
ZOOM_ROUNDS = 4
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class LimitedRange:
    """
    The omega range meeting the robot's limits, and which limit binds each end.

    Attributes
    ----------
    omega_min, omega_max : float or None
        The range [rad/s]; None when no omega meets every limit.
    binding_min, binding_max : str
        The limit, and its cable, that sets each end (``tension_min (cable 2)``).

    """

    omega_min: Optional[float]
    omega_max: Optional[float]
    binding_min: str
    binding_max: str

    @property
    def empty(self) -> bool:
        """Whether no omega meets every limit."""
        return self.omega_max is None

    def to_dict(self) -> dict:
        """Return the range and its binding limits as plain data for reports."""
        return {'omega_min': self.omega_min, 'omega_max': self.omega_max,
                'binding_min': self.binding_min, 'binding_max': self.binding_max}


def affine_tensions(robot: Robot, ellipse: Ellipse, psi: np.ndarray) -> Tuple[np.ndarray, ...]:
    """
    Return the tensions at each psi as ``slope * omega^2 + offset`` (periodic motion, eq. 15).

    Newton's law ``sum_i (tau_i / rho_i) w_i = m (p_ddot - g)`` with ``w_i = a_i - p`` (eqs.
    6-7) solved by Cramer's rule: ``tau_i = m rho_i f . (w_j x w_k) / det W`` for cyclic
    (i, j, k), with ``f = -p_d`` for the slope and ``f = (0, 0, g)`` for the offset.

    Parameters
    ----------
    robot, ellipse
        As for every function here (the module docstring).
    psi : array of shape (n,)
        The phases [rad].

    Returns
    -------
    (array, array), each of shape (n, 3)
        slope [N s^2/rad^2] and offset [N].

    """
    d = ellipse.displacement(psi)  # p_d(psi), (n, 3)
    w = robot.anchors[None, :, :] - (np.array(ellipse.center) + d)[:, None, :]  # w_i, (n, 3, 3)
    nu = _cyclic_cross(w)
    det = np.einsum('nj,nj->n', w[:, 0], nu[:, 0])  # det W = w_1 . (w_2 x w_3)
    scale = robot.mass * np.sqrt(np.einsum('nij,nij->ni', w, w)) / det[:, None]
    slope = -scale * np.einsum('nij,nj->ni', nu, d)
    offset = scale * (robot.gravity * nu[:, :, 2])
    return slope, offset


def major_semi_axis(ellipse: Ellipse) -> float:
    """Return the ellipse's semi-major axis A [m] (App. A): the largest |p_d(psi)|."""
    return semi_major(ellipse.p_dc, ellipse.p_ds)


def semi_major(p_dc: np.ndarray, p_ds: np.ndarray) -> float:
    """
    Return the largest |p_dc sin(psi) + p_ds cos(psi)| over psi: the semi-major axis.

    Parameters
    ----------
    p_dc, p_ds : array of shape (3,)
        p_{d,c} and p_{d,s} of eq. (22) [m].

    Returns
    -------
    float
        The semi-major axis A [m], the root of the Gram matrix's larger eigenvalue.

    """
    aa, bb = float(np.dot(p_dc, p_dc)), float(np.dot(p_ds, p_ds))
    ab = float(np.dot(p_dc, p_ds))
    return math.sqrt(0.5 * (aa + bb) + math.hypot(0.5 * (aa - bb), ab))


def refine_max(func: Callable[[np.ndarray], np.ndarray], lo: float = 0.0,
               hi: float = TWO_PI, grid: int = GRID) -> Tuple[float, float, int]:
    """
    Return the global max of func(x)[:, col] over x in [lo, hi] and over the columns.

    Parameters
    ----------
    func : callable
        x of shape (n,) -> values of shape (n, columns).
    lo, hi : float
        The interval (for phases, [0, 2 pi] rad).
    grid : int
        The grid's points before the zoom.

    Returns
    -------
    (float, float, int)
        The maximum, where (x) and in which column (0-based).

    """
    values, where = refine_columns(func, lo, hi, grid)
    col = int(np.argmax(values))
    return float(values[col]), float(where[col]), col


def refine_columns(func: Callable[[np.ndarray], np.ndarray], lo: float = 0.0,
                   hi: float = TWO_PI, grid: int = GRID) -> Tuple[np.ndarray, np.ndarray]:
    """
    Per column, the max of func(x)[:, col] over x in [lo, hi] and where: grid, then zoom.

    The best two separated grid maxima of every column are zoomed on together: each round
    evaluates func once on all their local grids.

    Parameters
    ----------
    func : callable
        x of shape (n,) -> values of shape (n, columns).
    lo, hi : float
        The interval.
    grid : int
        The grid's points before the zoom.

    Returns
    -------
    (array, array), each of shape (columns,)
        Each column's maximum and the x where it is reached.

    """
    x = np.linspace(lo, hi, grid)
    values = func(x)
    cols, picks = [], []
    for col in range(values.shape[1]):
        for k in _local_maxima(values[:, col]):
            cols.append(col)
            picks.append(k)
    cols_a, picks_a = np.array(cols, dtype=np.intp), np.array(picks, dtype=np.intp)
    best_x, best_v = x[picks_a], values[picks_a, cols_a]
    step = (hi - lo) / (grid - 1)
    offsets = np.linspace(-1.0, 1.0, ZOOM_POINTS)
    rows = np.arange(cols_a.size)
    for _ in range(ZOOM_ROUNDS):
        local = best_x[:, None] + step * offsets[None, :]
        v = func(local.ravel()).reshape(cols_a.size, ZOOM_POINTS, -1)[rows, :, cols_a]
        k = np.argmax(v, axis=1)
        top = v[rows, k]
        better = top >= best_v
        best_x = np.where(better, local[rows, k], best_x)
        best_v = np.where(better, top, best_v)
        step = 2.0 * step / (ZOOM_POINTS - 1)
    out_v = np.full(values.shape[1], -math.inf)
    out_x = np.full(values.shape[1], lo)
    for j in range(cols_a.size):
        if best_v[j] > out_v[cols_a[j]]:
            out_v[cols_a[j]], out_x[cols_a[j]] = best_v[j], best_x[j]
    return out_v, out_x


def _local_maxima(column: np.ndarray, keep: int = 2) -> list:
    """Return the best `keep` grid maxima that are not neighbours of one another."""
    order = np.argsort(column)[::-1]
    chosen: list = []
    for k in order[:8 * keep]:
        if all(abs(int(k) - c) > 2 for c in chosen):
            chosen.append(int(k))
        if len(chosen) == keep:
            break
    return chosen


def min_tension(robot: Robot, ellipse: Ellipse, omega: float) -> Tuple[float, int, float]:
    """
    Return the lowest tension over a period of periodic motion at omega [rad/s].

    Parameters
    ----------
    robot, ellipse
        As for every function here (the module docstring).
    omega : float
        The frequency [rad/s].

    Returns
    -------
    (float, int, float)
        The tension [N], its cable (1..3) and the phase psi [rad] in [0, 2 pi) where it is
        reached: a direct solve on a grid of GRID phases, the extreme refined by zooming.

    """
    w = omega * omega

    def negative(psi: np.ndarray) -> np.ndarray:
        slope, offset = affine_tensions(robot, ellipse, psi)
        return -(slope * w + offset)

    value, psi, col = refine_max(negative)
    return -value, col + 1, psi % TWO_PI


def hold_margin(robot: Robot, center: np.ndarray, p_dc: np.ndarray, p_ds: np.ndarray,
                omega: float) -> float:
    """
    Return the lowest tension minus tension_min [N] over a period at omega.

    The ellipse is ``center + p_dc sin(psi) + p_ds cos(psi)`` [m]. By Cramer's rule
    ``tau_i = m rho_i mu_i / |D(p)|``, with ``mu_i = C_i cos(psi) + D_i sin(psi) + E_i``
    (eqs. 20-22) and ``|D(p)| = N depth(p)`` (eq. 10), at HOLD_GRID phases, each extreme
    sharpened by a parabola. Memoised: a stream asks for the same hold at every phase.

    Parameters
    ----------
    robot : Robot
        The anchors, mass, gravity and tension_min.
    center, p_dc, p_ds : array of shape (3,)
        p_C, p_{d,c}, p_{d,s} [m] (eq. 22).
    omega : float
        The constant frequency [rad/s].

    Returns
    -------
    float
        min over the period and the cables of tau_i - tension_min [N] (< 0: too slack).

    """
    key = (robot.a, robot.mass, robot.gravity, robot.limits.tension_min,
           tuple(float(x) for x in center), tuple(float(x) for x in p_dc),
           tuple(float(x) for x in p_ds), float(omega))
    found = _HOLDS.get(key)
    if found is None:
        if len(_HOLDS) >= HOLD_MEMO:
            _HOLDS.clear()
        found = _HOLDS[key] = _hold_margin(robot, key[4:7], omega)
    return found


def clear_hold_margins() -> None:
    """Forget the memoised hold margins."""
    _HOLDS.clear()


def _hold_margin(robot: Robot, ev: tuple, omega: float) -> float:
    """Compute hold_margin for the ellipse vectors (centre, p_dc, p_ds)."""
    from . import coefficients as co

    vectors = co.EllipseVectors(*ev)
    w = omega * omega  # w = omega^2 (Sec. 4)
    coefs = co.cables(robot, vectors)
    big_c = np.array([[c.c_v * w + c.c_c] for c in coefs])  # C_i, eq. (21) with psi_ddot = 0
    big_d = np.array([[c.d_v * w + c.d_c] for c in coefs])  # D_i, eq. (21)
    big_e = np.array([[c.e_c] for c in coefs])  # E_i = E_{i,c}, eq. (21)
    pl = co.plane(robot, vectors)
    psi = np.linspace(0.0, TWO_PI, HOLD_GRID + 1)
    sin, cos = np.sin(psi), np.cos(psi)
    mu = big_c * cos + big_d * sin + big_e  # mu_i, eq. (20), (3, HOLD_GRID + 1)
    depth = -(pl.q0 + pl.qs * sin + pl.qc * cos)  # depth below the plane [m], eq. (10)
    p = np.array(ev[0]) + np.outer(sin, ev[1]) + np.outer(cos, ev[2])
    rho = np.linalg.norm(p[None, :, :] - robot.anchors[:, None, :], axis=2)
    tau = (robot.mass / robot.normal_norm) * rho * mu / depth
    return -_parabolic_peak(-tau.T) - robot.limits.tension_min


def _cyclic_cross(w: np.ndarray) -> np.ndarray:
    """nu_i = w_j x w_k for cyclic (i, j, k), for w of shape (n, 3, 3) (anchors on axis 1)."""
    u, v = w[:, [1, 2, 0]], w[:, [2, 0, 1]]
    nu = np.empty_like(w)
    nu[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    nu[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    nu[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return nu


def _parabolic_peak(values: np.ndarray) -> float:
    """Max over samples (rows) and columns, each interior maximum sharpened by a parabola."""
    left, mid, right = values[:-2], values[1:-1], values[2:]
    curve = left - 2.0 * mid + right
    with np.errstate(divide='ignore', invalid='ignore'):
        vertex = mid - (right - left) ** 2 / (8.0 * curve)
    interior = (mid >= left) & (mid >= right) & (curve < 0.0)
    return float(max(values.max(), np.where(interior, vertex, -np.inf).max()))


def max_tension(robot: Robot, ellipse: Ellipse, omega: float) -> Tuple[float, int, float]:
    """
    Return the highest tension over a period of periodic motion at omega.

    Parameters
    ----------
    robot, ellipse
        As for every function here (the module docstring).
    omega : float
        The frequency [rad/s].

    Returns
    -------
    (float, int, float)
        The tension [N], its cable (1..3) and the phase psi [rad] in [0, 2 pi), as
        ``min_tension``.

    """
    w = omega * omega
    value, psi, col = refine_max(lambda x: _affine_at(robot, ellipse, x, w))
    return value, col + 1, psi % TWO_PI


def _affine_at(robot: Robot, ellipse: Ellipse, psi: np.ndarray, w: float) -> np.ndarray:
    """Return the tensions [N], (n, 3), at phases psi and w = omega^2."""
    slope, offset = affine_tensions(robot, ellipse, psi)
    return slope * w + offset


def limited_range(robot: Robot, ellipse: Ellipse, check: Any = None) -> LimitedRange:
    """
    Return the omega interval keeping every tension, speed and acceleration within limits.

    Eq. (27)'s range when only accel_max is set (its bound ``omega^2 <= accel_max / A``, A the
    semi-major axis, is closed-form), else ``numerical_range``, then capped by accel_max.

    Parameters
    ----------
    robot, ellipse
        As for every function here (the module docstring).
    check : PeriodicCheck, optional
        The ellipse's ``check_periodic``, when the caller has it.

    Returns
    -------
    LimitedRange
        omega_min, omega_max [rad/s] and the limit binding each end.

    """
    lim = robot.limits
    if lim.numerical:
        found = numerical_range(robot, ellipse)
    else:
        found = _paper_range(robot, ellipse, check)
    if found.empty or not math.isfinite(lim.accel_max):
        return found
    omega_accel = math.sqrt(lim.accel_max / major_semi_axis(ellipse))
    if omega_accel >= found.omega_max:
        return found
    if omega_accel < found.omega_min:
        return LimitedRange(None, None, found.binding_min, 'accel_max')
    return LimitedRange(found.omega_min, omega_accel, found.binding_min, 'accel_max')


def _paper_range(robot: Robot, ellipse: Ellipse, check: Any = None) -> LimitedRange:
    """Return the closed-form range of eq. (27): taut cables, what tension_min = 0 asks."""
    from .periodic import check_periodic

    check = check_periodic(robot, ellipse) if check is None else check
    if not check.range_ok:
        return LimitedRange(None, None, 'tension_min', 'tension_min')
    low = max(check.cables, key=lambda r: r.omega_min)
    high = min(check.cables, key=lambda r: r.omega_max)
    return LimitedRange(check.omega_min, check.omega_max, f'tension_min (cable {low.cable})',
                        f'tension_min (cable {high.cable})')


def numerical_range(robot: Robot, ellipse: Ellipse) -> LimitedRange:
    """
    Return the range meeting tension_min, tension_max and cable_speed_max, numerically.

    Tensions are affine in w = omega^2 at each phase (``affine_tensions``), so each limit
    bounds w on one side there: the range's ends are extrema over psi of those bounds, found
    by direct solves at GRID phases and refined by zooming. With tension_min = 0 and no other
    limit it is eq. (27)'s range to 1e-9 rad/s, by brute force.

    Parameters
    ----------
    robot, ellipse
        As for every function here (the module docstring).

    Returns
    -------
    LimitedRange
        omega_min, omega_max [rad/s] and the limit binding each end.

    """
    lim = robot.limits
    levels = [('tension_min', lim.tension_min, True)]
    if math.isfinite(lim.tension_max):
        levels.append(('tension_max', lim.tension_max, False))

    def columns(psi: np.ndarray) -> np.ndarray:
        slope, offset = affine_tensions(robot, ellipse, psi)
        parts = [_bounds_on_w(slope, offset, level, at_min) for _, level, at_min in levels]
        return np.concatenate([c for pair in parts for c in pair], axis=1)

    values, _ = refine_columns(columns)
    lows, highs = [], []
    for n, (name, _, _) in enumerate(levels):
        low, high = values[6 * n:6 * n + 3], -values[6 * n + 3:6 * n + 6]
        lows.append((float(low.max()), f'{name} (cable {int(np.argmax(low)) + 1})'))
        highs.append((float(high.min()), f'{name} (cable {int(np.argmin(high)) + 1})'))
    w_lo, why_lo = max(lows, key=lambda item: item[0])
    w_hi, why_hi = min(highs, key=lambda item: item[0])
    if math.isfinite(lim.cable_speed_max):
        omega_speed, cable = _speed_bound(robot, ellipse, lim.cable_speed_max)
        if omega_speed * omega_speed < w_hi:
            w_hi, why_hi = omega_speed * omega_speed, f'cable_speed_max (cable {cable})'
    w_lo = max(w_lo, 0.0)
    if not (w_hi > 0.0 and w_lo <= w_hi) or not math.isfinite(w_lo):
        return LimitedRange(None, None, why_lo, why_hi)
    return LimitedRange(math.sqrt(w_lo), math.sqrt(w_hi), why_lo, why_hi)


def _bounds_on_w(slope: np.ndarray, offset: np.ndarray, level: float,
                 at_min: bool) -> Tuple[np.ndarray, np.ndarray]:
    """
    Per psi and cable: the lower bound on w, and minus the upper bound, from one limit.

    ``slope w + offset >= level`` (at_min, tension_min) or ``<= level`` (tension_max) bounds
    w from below where the slope has one sign and from above where it has the other; where
    the slope vanishes the limit holds for every w, or for none.
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = (level - offset) / slope
    flat = slope == 0.0
    violated = (offset < level) if at_min else (offset > level)
    out = []
    for lower in (True, False):
        ok = slope > 0.0 if lower == at_min else slope < 0.0
        signed = np.where(ok, ratio if lower else -ratio, -np.inf)
        out.append(np.where(flat & violated, np.inf, signed))
    return out[0], out[1]


def _speed_bound(robot: Robot, ellipse: Ellipse, speed_max: float) -> Tuple[float, int]:
    """Return the bound omega <= speed_max / max |d rho_i / d psi| [rad/s] and its cable."""
    def slopes(psi: np.ndarray) -> np.ndarray:
        p = ellipse.position(psi)
        diff = p[:, None, :] - robot.anchors
        rho = cable_lengths(robot, p)
        return np.abs(np.einsum('nij,nj->ni', diff, ellipse.derivative(psi)) / rho)

    value, _, col = refine_max(slopes)
    return (speed_max / value if value > 0.0 else math.inf), col + 1


def full_check(robot: Robot, ellipse: Ellipse, omega: Optional[float] = None) -> dict:
    """
    Run the paper's check plus the robot's limits and, at omega, the tension extremes.

    Parameters
    ----------
    robot : Robot
        The anchors, mass, gravity and limits (the limits count here).
    ellipse : Ellipse
        The ellipse (eq. 1).
    omega : float, optional
        A frequency [rad/s] to check at.

    Returns
    -------
    dict
        ``PeriodicCheck.to_dict`` with ``limited`` (the range within the limits), and at
        omega ``min_tension`` and ``max_tension`` [N] (value, cable, psi); ``feasible`` and
        ``reasons`` cover the limits too (msg_docs/requests.md, Check report).

    """
    # Local import keeps periodic (closed forms) and this module (numerics) one-directional.
    from .periodic import check_periodic, Reason

    check = check_periodic(robot, ellipse, omega)
    report = check.to_dict()
    reasons = list(check.reasons)
    if check.range_ok and robot.limits.active:
        limited = limited_range(robot, ellipse)
        report['limited'] = limited.to_dict()
        reasons.extend(_limit_reasons(limited, omega, Reason))
    if omega is not None and check.below_plane and check.in_workspace and omega > 0.0 \
            and math.isfinite(omega):
        value, cable, psi = min_tension(robot, ellipse, omega)
        high, high_cable, high_psi = max_tension(robot, ellipse, omega)
        report['min_tension'] = {'value': value, 'cable': cable, 'psi': psi}
        report['max_tension'] = {'value': high, 'cable': high_cable, 'psi': high_psi}
    report['feasible'] = not reasons
    report['reasons'] = [r.to_dict() for r in reasons]
    return report


def _limit_reasons(limited: LimitedRange, omega: Optional[float], reason_type: type) -> list:
    """Return the Reasons (reason_type) the limits refuse: an empty range, or omega outside."""
    if limited.empty:
        return [reason_type('limits', 'no frequency meets the robot limits (bounded by '
                            f'{limited.binding_min} from below and {limited.binding_max} '
                            'from above)')]
    if omega is None or limited.omega_min <= omega <= limited.omega_max:
        return []
    binding = limited.binding_min if omega < limited.omega_min else limited.binding_max
    return [reason_type('limits', f'omega {omega:.6g} rad/s is outside the range '
                        f'[{limited.omega_min:.6g}, {limited.omega_max:.6g}] rad/s that meets '
                        f'the robot limits (bound by {binding})', None,
                        omega - limited.omega_max if omega > limited.omega_max
                        else omega - limited.omega_min)]
