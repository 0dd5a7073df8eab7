"""
The brute-force reference the closed form is compared with: direct tension solves.

``BruteForce`` samples the phase and intersects half-lines in ``w = omega^2`` (no
refinement: fast, less accurate); ``brute_refined`` refines each binding extreme to the
closed form's accuracy (``core.feasibility.numerical_range``).
"""

import math
from typing import Any, List, Tuple

import numpy as np

from ..core.ellipse import Ellipse
from ..core.robot import Robot

BRUTE_SAMPLES = 1000


class BruteForce:
    """
    The omega range from direct tension solves at fixed phase samples, without refinement.

    At each sample psi_k the acceleration is ``-w p_d(psi_k)`` with ``w = omega^2``, so
    ``tau = slope w + offset``: one solve with two right-hand sides gives both, and the
    range is the intersection of the half-lines ``tau_i >= 0`` (test/reference.py without
    its golden-section refinement). The sample grid is computed once, as a real checker
    would. ``method`` is ``cramer`` (all samples and cables as stacked component arrays,
    explicit 3x3 inverse) or ``solve`` (batched ``numpy.linalg.solve``).
    """

    def __init__(self, samples: int = BRUTE_SAMPLES) -> None:
        psi = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
        self.samples = samples
        self.sin, self.cos = np.sin(psi), np.cos(psi)

    def range_cramer(self, robot: Robot, center: np.ndarray, p_dc: np.ndarray,
                     p_ds: np.ndarray) -> Tuple[Any, Any]:
        """
        Return (w_min, w_max) via explicit 3x3 inverses over stacked component arrays.

        The inputs have shape (..., 3): one ellipse, or a batch of them for a throughput
        comparison with ``check_batch``; the outputs have the leading shape.
        """
        d = p_dc[..., :, None] * self.sin + p_ds[..., :, None] * self.cos
        # u[..., i, :, n]: unit vector from the end effector to anchor i at sample n
        u = (robot.anchors - center[..., None, :])[..., None] - d[..., None, :, :]
        u *= 1.0 / np.sqrt((u * u).sum(axis=-2))[..., None, :]
        uj, uk = u[..., [1, 2, 0], :, :], u[..., [2, 0, 1], :, :]
        c = np.empty_like(u)
        for k, (m, n) in enumerate(((1, 2), (2, 0), (0, 1))):
            np.multiply(uj[..., m, :], uk[..., n, :], out=c[..., k, :])
            c[..., k, :] -= uj[..., n, :] * uk[..., m, :]
        inv_det = 1.0 / (u[..., 0, :, :] * c[..., 0, :, :]).sum(axis=-2)
        # m (acc - g): offset m (0, 0, g), slope -m p_d; tau_i = c_i . rhs / det
        offset = c[..., 2, :] * (robot.mass * robot.gravity * inv_det)[..., None, :]
        slope = (c * d[..., None, :, :]).sum(axis=-2) * (-robot.mass * inv_det)[..., None, :]
        return half_lines(slope, offset)

    def range_solve(self, robot: Robot, center: np.ndarray, p_dc: np.ndarray,
                    p_ds: np.ndarray) -> Tuple[float, float]:
        """Return (w_min, w_max) via one batched numpy.linalg.solve with two right sides."""
        d = self.sin[:, None] * p_dc + self.cos[:, None] * p_ds
        u = robot.anchors[None] - (center + d)[:, None, :]
        u /= np.linalg.norm(u, axis=2, keepdims=True)
        rhs = np.empty((self.samples, 3, 2))
        rhs[:, :, 0] = (0.0, 0.0, robot.mass * robot.gravity)
        rhs[:, :, 1] = -robot.mass * d
        tau = np.linalg.solve(np.swapaxes(u, 1, 2), rhs)
        return half_lines(tau[:, :, 1], tau[:, :, 0])


def half_lines(slope: np.ndarray, offset: np.ndarray) -> Tuple[Any, Any]:
    """
    Intersect slope w + offset >= 0 over the last two axes: (w_min >= 0, w_max).

    NaN where a zero slope meets a negative offset (no w at all); floats for 2-D inputs.
    """
    pos = slope > 0.0
    neg = slope < 0.0
    sloped = pos | neg
    ratio = np.divide(offset, slope, out=np.zeros_like(slope), where=sloped)
    w_min = np.maximum(-ratio.min(axis=(-2, -1), initial=np.inf, where=pos), 0.0)
    w_max = -ratio.max(axis=(-2, -1), initial=-np.inf, where=neg)
    if not sloped.all():
        dead = ((offset < 0.0) & ~sloped).any(axis=(-2, -1))
        w_min, w_max = np.where(dead, np.nan, w_min), np.where(dead, np.nan, w_max)
    if slope.ndim == 2:
        return float(w_min), float(w_max)
    return w_min, w_max


def relative_errors(check: Any, w_min: float, w_max: float) -> List[float]:
    """Relative errors of the sampled omega bounds against the closed form (finite ones)."""
    out = []
    for exact, sampled in ((check.omega_min, w_min), (check.omega_max, w_max)):
        if exact and math.isfinite(exact) and sampled >= 0.0:
            out.append(abs(math.sqrt(sampled) - exact) / exact)
    return out


def brute_refined(robot: Robot, ellipse: Ellipse) -> tuple:
    """Return the range from sampled direct solves refined to the closed form's accuracy."""
    from ..core.feasibility import numerical_range
    result = numerical_range(robot, ellipse)
    return result.omega_min, result.omega_max
