"""
Kinematics and inverse dynamics along any sampled trajectory (direct solve, eqs. 6-7).

These functions are the physics ground truth: tensions come from solving Newton's law
``sum_i tau_i u_i = m (p_ddot - g)`` with ``u_i = (a_i - p) / rho_i``, never from the
closed forms, so they also serve to verify them.
"""

import math
from typing import Any, List, Optional, Sequence

import numpy as np

from .robot import Robot


def cable_lengths(robot: Robot, p: Any) -> np.ndarray:
    """
    Return the cable lengths rho_i = |p - a_i| (Sec. 2).

    Parameters
    ----------
    robot : Robot
        The anchors a_i.
    p : array_like, shape (..., 3)
        End-effector positions [m].

    Returns
    -------
    array of shape (..., 3)
        rho_1..3 [m].

    """
    p = np.asarray(p, dtype=float)
    return np.linalg.norm(p[..., None, :] - robot.anchors, axis=-1)


def cable_rates(robot: Robot, p: Any, v: Any) -> np.ndarray:
    """
    Return the cable rates d rho_i / dt = (p - a_i) . v / rho_i [m/s], shape (..., 3).

    Parameters
    ----------
    robot : Robot
        The anchors a_i.
    p, v : array_like, shape (..., 3)
        Position [m] and velocity [m/s] of the end effector.

    Returns
    -------
    array of shape (..., 3)
        rho_dot_1..3 [m/s].

    """
    p = np.asarray(p, dtype=float)
    diff = p[..., None, :] - robot.anchors
    rho = np.linalg.norm(diff, axis=-1)
    return np.einsum('...ij,...j->...i', diff, np.asarray(v, dtype=float)) / rho


def cable_accelerations(robot: Robot, p: Any, v: Any, acc: Any) -> np.ndarray:
    """
    Return the second derivatives of the cable lengths [m/s^2], shape (..., 3).

    Differentiating ``rho_i rho_dot_i = (p - a_i) . v`` once more gives
    ``d2 rho_i / dt2 = (|v|^2 + (p - a_i) . acc - rho_dot_i^2) / rho_i``.

    Parameters
    ----------
    robot : Robot
        The anchors a_i.
    p, v, acc : array_like, shape (..., 3)
        Position [m], velocity [m/s] and acceleration [m/s^2] of the end effector.

    Returns
    -------
    array of shape (..., 3)
        rho_ddot_1..3 [m/s^2].

    """
    return cable_kinematics(robot, p, v, acc)[2]


def cable_kinematics(robot: Robot, p: Any, v: Any, acc: Any) -> tuple:
    """
    Return the cable lengths [m], rates [m/s] and second derivatives [m/s^2] at once.

    Parameters
    ----------
    robot : Robot
        The anchors a_i.
    p, v, acc : array_like, shape (..., 3)
        Position [m], velocity [m/s] and acceleration [m/s^2] of the end effector.

    Returns
    -------
    (array, array, array), each of shape (..., 3)
        rho, rho_dot and rho_ddot (``cable_rates``, ``cable_accelerations``).

    """
    p = np.asarray(p, dtype=float)
    v = np.asarray(v, dtype=float)
    diff = p[..., None, :] - robot.anchors
    rho = np.linalg.norm(diff, axis=-1)
    rate = np.einsum('...ij,...j->...i', diff, v) / rho
    along = np.einsum('...ij,...j->...i', diff, np.asarray(acc, dtype=float))
    speed2 = np.einsum('...j,...j->...', v, v)[..., None]
    return rho, rate, (speed2 + along - rate * rate) / rho


def tensions(robot: Robot, p: Any, acc: Any) -> np.ndarray:
    """
    Return the tensions [N] from Newton's law at points with given accelerations (eqs. 6-7).

    ``sum_i tau_i u_i = m (p_ddot - g)``, ``u_i`` the unit vector from p to anchor i, solved
    directly (the ground truth every closed form is checked against).

    Parameters
    ----------
    robot : Robot
        The anchors, mass and gravity.
    p, acc : array_like, shape (..., 3)
        Positions [m] and accelerations [m/s^2] of the end effector.

    Returns
    -------
    array of shape (..., 3)
        tau_1..3 [N]; negative where a cable would have to push.

    """
    p = np.asarray(p, dtype=float)
    acc = np.asarray(acc, dtype=float)
    u = robot.anchors - p[..., None, :]
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    rhs = robot.mass * (acc - robot.gravity_vector)
    # u has anchors on axis -2: the matrix with columns u_i is its transpose
    return np.linalg.solve(np.swapaxes(u, -1, -2), rhs[..., None])[..., 0]


def trilaterate(anchors: np.ndarray, lengths: Sequence[float], down: np.ndarray) -> np.ndarray:
    """
    Return the point at the given distances from the three anchors, on the ``down`` side.

    Of the two mirror solutions about the anchor plane, the one with a positive component
    along ``down`` (the direction gravity pulls) is returned.

    Parameters
    ----------
    anchors : array_like, shape (3, 3)
        The anchors a_i row by row [m].
    lengths : sequence of 3 floats
        The cable lengths rho_1..3 [m].
    down : array of shape (3,)
        The side of the anchor plane to return (gravity's direction, any length).

    Returns
    -------
    array of shape (3,)
        The end-effector position p [m].

    Raises
    ------
    ValueError
        When the three spheres do not meet.

    """
    a1, a2, a3 = (np.asarray(row, dtype=float) for row in anchors)
    r1, r2, r3 = lengths
    d = float(np.linalg.norm(a2 - a1))
    ex = (a2 - a1) / d
    i = float(ex @ (a3 - a1))
    ey = a3 - a1 - i * ex
    j = float(np.linalg.norm(ey))
    ey = ey / j
    ez = np.cross(ex, ey)
    x = (r1 * r1 - r2 * r2 + d * d) / (2.0 * d)
    y = (r1 * r1 - r3 * r3 + i * i + j * j) / (2.0 * j) - i * x / j
    z2 = r1 * r1 - x * x - y * y
    if z2 < 0.0:
        raise ValueError(f'cable lengths {list(lengths)} m do not meet at a point '
                         f'(they miss by {math.sqrt(-z2):.3g} m)')
    z = math.sqrt(z2)
    if float(ez @ down) < 0.0:
        z = -z
    return a1 + x * ex + y * ey + z * ez


class Trilaterator:
    """
    ``trilaterate`` for one robot, its anchor frame precomputed, in plain floats.

    Parameters
    ----------
    anchors : array_like, shape (3, 3)
        The anchors a_i row by row [m].
    down : array_like, shape (3,)
        The side of the anchor plane to return (gravity's direction).

    """

    def __init__(self, anchors: np.ndarray, down: np.ndarray) -> None:
        """Precompute the frame of the anchors (a stream rate solve costs a few us)."""
        a1, a2, a3 = (np.asarray(row, dtype=float) for row in anchors)
        self.d = float(np.linalg.norm(a2 - a1))
        ex = (a2 - a1) / self.d
        self.i = float(ex @ (a3 - a1))
        ey = a3 - a1 - self.i * ex
        self.j = float(np.linalg.norm(ey))
        ey = ey / self.j
        ez = np.cross(ex, ey)
        if float(ez @ np.asarray(down, dtype=float)) < 0.0:
            ez = -ez  # the root with z >= 0 is then the one on the down side
        self._rows = [a1.tolist(), ex.tolist(), ey.tolist(), ez.tolist()]

    def __call__(self, r1: float, r2: float, r3: float) -> Optional[List[float]]:
        """
        Return the point at these distances on the down side, or None if none exists.

        Parameters
        ----------
        r1, r2, r3 : float
            The cable lengths rho_1..3 [m].

        Returns
        -------
        list of 3 floats or None
            The end-effector position p [m]; None when the three spheres do not meet.

        """
        d, i, j = self.d, self.i, self.j
        x = (r1 * r1 - r2 * r2 + d * d) / (2.0 * d)
        y = (r1 * r1 - r3 * r3 + i * i + j * j) / (2.0 * j) - i * x / j
        z2 = r1 * r1 - x * x - y * y
        if not z2 >= 0.0:
            return None
        z = math.sqrt(z2)
        a, ex, ey, ez = self._rows
        return [a[k] + x * ex[k] + y * ey[k] + z * ez[k] for k in range(3)]


def position_from_lengths(robot: Robot, lengths: Sequence[float]) -> np.ndarray:
    """
    Return the end-effector position below the anchor plane from the cable lengths.

    Parameters
    ----------
    robot : Robot
        The anchors and gravity (the side of the plane to return).
    lengths : sequence of 3 floats
        The cable lengths rho_1..3 [m].

    Returns
    -------
    array of shape (3,)
        The end-effector position p [m].

    Raises
    ------
    ValueError
        When the three spheres do not meet.

    """
    return trilaterate(robot.anchors, lengths, robot.gravity_vector)
