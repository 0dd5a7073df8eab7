"""
Kinematics and inverse dynamics along any sampled trajectory (direct solve, eqs. 6-7).

These functions are the physics ground truth: tensions come from solving Newton's law
``sum_i tau_i u_i = m (p_ddot - g)`` with ``u_i = (a_i - p) / rho_i``, never from the
closed forms, so they also serve to verify them.
"""

from typing import Any, NamedTuple

import numpy as np

from .robot import Robot


class CableState(NamedTuple):
    """Cable lengths rho_i [m], their rates [m/s] and tensions tau_i [N], shape (..., 3)."""

    rho: np.ndarray
    rho_dot: np.ndarray
    tau: np.ndarray


def cable_lengths(robot: Robot, p: Any) -> np.ndarray:
    """rho_i = |p - a_i| for points p of shape (..., 3)."""
    p = np.asarray(p, dtype=float)
    return np.linalg.norm(p[..., None, :] - robot.anchors, axis=-1)


def cable_rates(robot: Robot, p: Any, v: Any) -> np.ndarray:
    """Return the cable rates d rho_i / dt = (p - a_i) . v / rho_i."""
    p = np.asarray(p, dtype=float)
    diff = p[..., None, :] - robot.anchors
    rho = np.linalg.norm(diff, axis=-1)
    return np.einsum('...ij,...j->...i', diff, np.asarray(v, dtype=float)) / rho


def tensions(robot: Robot, p: Any, acc: Any) -> np.ndarray:
    """Tensions [N] from Newton's law at points p with accelerations acc (direct solve)."""
    p = np.asarray(p, dtype=float)
    acc = np.asarray(acc, dtype=float)
    u = robot.anchors - p[..., None, :]
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    rhs = robot.mass * (acc - robot.gravity_vector)
    # u has anchors on axis -2: the matrix with columns u_i is its transpose
    return np.linalg.solve(np.swapaxes(u, -1, -2), rhs[..., None])[..., 0]


def cable_state(robot: Robot, p: Any, v: Any, acc: Any) -> CableState:
    """Lengths, rates and tensions at once."""
    return CableState(cable_lengths(robot, p), cable_rates(robot, p, v), tensions(robot, p, acc))


def periodic_motion(ellipse: Any, omega: float, t: Any, psi0: float = 0.0) -> tuple:
    """Position, velocity, acceleration on an ellipse at constant omega (eq. 15)."""
    psi = psi0 + omega * np.asarray(t, dtype=float)
    d = ellipse.displacement(psi)
    return np.array(ellipse.center) + d, omega * ellipse.derivative(psi), -omega * omega * d
