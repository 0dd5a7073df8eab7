"""
Numerical feasibility beyond the paper: tension and cable-speed limits, minimum tension.

No closed form exists once tensions must stay above a preload ``tension_min > 0`` or below
``tension_max``, or cable speeds below ``cable_speed_max``. But at a fixed point of the
ellipse the tensions are affine in ``w = omega^2`` (the acceleration is ``-w p_d``), so each
limit bounds ``w`` on one side and the feasible set is one interval of ``w``: its ends are
extrema over psi of smooth functions, found on a grid and refined by zooming.
"""

from dataclasses import dataclass
import math
from typing import Callable, Optional, Tuple

import numpy as np

from .dynamics import cable_lengths, tensions
from .ellipse import Ellipse
from .robot import Robot

GRID = 512
ZOOM_POINTS = 33
ZOOM_ROUNDS = 4
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class LimitedRange:
    """Omega range meeting the robot's limits; None bounds when empty."""

    omega_min: Optional[float]
    omega_max: Optional[float]
    binding_min: str
    binding_max: str

    @property
    def empty(self) -> bool:
        """Whether no omega meets every limit."""
        return self.omega_max is None

    def to_dict(self) -> dict:
        """Plain-data form for reports."""
        return {'omega_min': self.omega_min, 'omega_max': self.omega_max,
                'binding_min': self.binding_min, 'binding_max': self.binding_max}


def affine_tensions(robot: Robot, ellipse: Ellipse, psi: np.ndarray) -> Tuple[np.ndarray, ...]:
    """Tensions as slope * omega^2 + offset at each psi, both from the direct solve."""
    p = ellipse.position(psi)
    slope = tensions(robot, p, -ellipse.displacement(psi)) - tensions(robot, p, 0.0 * p)
    offset = tensions(robot, p, 0.0 * p)
    return slope, offset


def refine_max(func: Callable[[np.ndarray], np.ndarray], lo: float = 0.0,
               hi: float = TWO_PI, grid: int = GRID) -> Tuple[float, float, int]:
    """Global max of func(x)[:, col] over x in [lo, hi]: (value, x, col), grid then zoom."""
    x = np.linspace(lo, hi, grid)
    values = func(x)
    best = (-math.inf, lo, 0)
    step = (hi - lo) / (grid - 1)
    for col in range(values.shape[1]):
        for k in _local_maxima(values[:, col]):
            candidate = _zoom(func, col, float(x[k]), step)
            if candidate[0] > best[0]:
                best = (candidate[0], candidate[1], col)
    return best


def _local_maxima(column: np.ndarray, keep: int = 2) -> list:
    """Return the best `keep` grid maxima that are not neighbours of one another."""
    order = np.argsort(column)[::-1]
    chosen: list = []
    for k in order[:8 * keep]:
        if not np.isfinite(column[k]) and column[k] < 0:
            break
        if all(abs(int(k) - c) > 2 for c in chosen):
            chosen.append(int(k))
        if len(chosen) == keep:
            break
    return chosen


def _zoom(func: Callable, col: int, x0: float, step: float) -> Tuple[float, float]:
    """Refine a grid maximum by repeated local grids around the best point."""
    best_x, best_v = x0, float(func(np.array([x0]))[0, col])
    for _ in range(ZOOM_ROUNDS):
        x = np.linspace(best_x - step, best_x + step, ZOOM_POINTS)
        v = func(x)[:, col]
        k = int(np.argmax(v))
        if v[k] >= best_v:
            best_x, best_v = float(x[k]), float(v[k])
        step = 2.0 * step / (ZOOM_POINTS - 1)
    return best_v, best_x


def min_tension(robot: Robot, ellipse: Ellipse, omega: float) -> Tuple[float, int, float]:
    """Minimum tension [N] over a period at omega: (value, cable 1..3, phase psi)."""
    w = omega * omega

    def negative(psi: np.ndarray) -> np.ndarray:
        slope, offset = affine_tensions(robot, ellipse, psi)
        return -(slope * w + offset)

    value, psi, col = refine_max(negative)
    return -value, col + 1, psi % TWO_PI


def max_tension(robot: Robot, ellipse: Ellipse, omega: float) -> Tuple[float, int, float]:
    """Maximum tension [N] over a period at omega: (value, cable 1..3, phase psi)."""
    w = omega * omega
    value, psi, col = refine_max(lambda x: _affine_at(robot, ellipse, x, w))
    return value, col + 1, psi % TWO_PI


def _affine_at(robot: Robot, ellipse: Ellipse, psi: np.ndarray, w: float) -> np.ndarray:
    slope, offset = affine_tensions(robot, ellipse, psi)
    return slope * w + offset


def limited_range(robot: Robot, ellipse: Ellipse) -> LimitedRange:
    """Return the omega interval keeping every tension and cable speed within the limits."""
    lim = robot.limits
    lows = [('tension_min', _bound(robot, ellipse, lim.tension_min, lower=True, at_min=True))]
    highs = [('tension_min', _bound(robot, ellipse, lim.tension_min, lower=False, at_min=True))]
    if math.isfinite(lim.tension_max):
        lows.append(('tension_max', _bound(robot, ellipse, lim.tension_max, True, False)))
        highs.append(('tension_max', _bound(robot, ellipse, lim.tension_max, False, False)))
    w_lo, why_lo = max(((v, f'{name} (cable {c})') for name, (v, c) in lows),
                       key=lambda item: item[0])
    w_hi, why_hi = min(((v, f'{name} (cable {c})') for name, (v, c) in highs),
                       key=lambda item: item[0])
    if math.isfinite(lim.cable_speed_max):
        omega_speed, cable = _speed_bound(robot, ellipse, lim.cable_speed_max)
        if omega_speed * omega_speed < w_hi:
            w_hi, why_hi = omega_speed * omega_speed, f'cable_speed_max (cable {cable})'
    w_lo = max(w_lo, 0.0)
    if not (w_hi > 0.0 and w_lo <= w_hi) or not math.isfinite(w_lo):
        return LimitedRange(None, None, why_lo, why_hi)
    return LimitedRange(math.sqrt(w_lo), math.sqrt(w_hi), why_lo, why_hi)


def _bound(robot: Robot, ellipse: Ellipse, level: float, lower: bool,
           at_min: bool) -> Tuple[float, int]:
    """Tightest bound on w from slope w + offset >= level (at_min) or <= level (tension_max)."""
    # A lower bound on w comes from points with slope > 0 for tension_min, slope < 0 for max.
    want_positive = lower == at_min

    def bounds(psi: np.ndarray) -> np.ndarray:
        slope, offset = affine_tensions(robot, ellipse, psi)
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = (level - offset) / slope
        ok = slope > 0.0 if want_positive else slope < 0.0
        # Where the slope vanishes the limit holds for every w, or for none.
        flat = slope == 0.0
        violated = (offset < level) if at_min else (offset > level)
        signed = np.where(ok, ratio if lower else -ratio, -np.inf)
        return np.where(flat & violated, np.inf, signed)

    value, _, col = refine_max(bounds)
    return (value if lower else -value), col + 1


def _speed_bound(robot: Robot, ellipse: Ellipse, speed_max: float) -> Tuple[float, int]:
    """Bound omega <= speed_max / max |d rho_i / d psi|."""
    def slopes(psi: np.ndarray) -> np.ndarray:
        p = ellipse.position(psi)
        diff = p[:, None, :] - robot.anchors
        rho = cable_lengths(robot, p)
        return np.abs(np.einsum('nij,nj->ni', diff, ellipse.derivative(psi)) / rho)

    value, _, col = refine_max(slopes)
    return (speed_max / value if value > 0.0 else math.inf), col + 1


def full_check(robot: Robot, ellipse: Ellipse, omega: Optional[float] = None) -> dict:
    """Run the paper's check plus the robot's limits and, at omega, the tension extremes [N]."""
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
