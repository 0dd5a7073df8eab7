"""
How a follower moves between the points of a trajectory: ros2_control's JTC interpolation.

``joint_trajectory_controller`` with positions, velocities and accelerations in every point
interpolates each joint by the quintic polynomial that matches position, velocity and
acceleration at both ends of a segment (its ``splines`` method); other fields (the cable
tensions, sent as ``effort``) go linearly. The generator uses this model to choose how
coarse the points of a stop tail may be; a follower may use it to command the winches.
ROS-free: numpy only.
"""

from typing import NamedTuple

import numpy as np


class Between(NamedTuple):
    """Interpolated values at n times: positions and tensions, shape (n, joints)."""

    position: np.ndarray
    effort: np.ndarray


def quintic_hermite(s: np.ndarray, h: np.ndarray, y0: np.ndarray, v0: np.ndarray,
                    a0: np.ndarray, y1: np.ndarray, v1: np.ndarray,
                    a1: np.ndarray) -> np.ndarray:
    """
    Return the quintic through (y0, v0, a0) and (y1, v1, a1) at fractions s of the segment.

    Parameters
    ----------
    s : array, shape (n,)
        Fraction of each segment elapsed, in [0, 1].
    h : array, shape (n,)
        Duration of each segment [s].
    y0, v0, a0, y1, v1, a1 : arrays, shape (n, joints)
        Value, first and second time derivatives at the segment's start and end.

    """
    s = s[:, None]
    h = h[:, None]
    s2 = s * s
    s3 = s2 * s
    s4 = s3 * s
    s5 = s4 * s
    h00 = 1.0 - 10.0 * s3 + 15.0 * s4 - 6.0 * s5
    h10 = s - 6.0 * s3 + 8.0 * s4 - 3.0 * s5
    h20 = 0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5
    h21 = 0.5 * s3 - s4 + 0.5 * s5
    h11 = -4.0 * s3 + 7.0 * s4 - 3.0 * s5
    h01 = 10.0 * s3 - 15.0 * s4 + 6.0 * s5
    return (h00 * y0 + h10 * h * v0 + h20 * h * h * a0 + h21 * h * h * a1 + h11 * h * v1
            + h01 * y1)


def between(t: np.ndarray, knots: np.ndarray, position: np.ndarray, velocity: np.ndarray,
            acceleration: np.ndarray, effort: np.ndarray) -> Between:
    """
    Return what a JTC-style follower commands at times t inside a trajectory's points.

    Parameters
    ----------
    t : array, shape (n,)
        Times [s] within [knots[0], knots[-1]].
    knots : array, shape (m,)
        The points' times [s], increasing.
    position, velocity, acceleration, effort : arrays, shape (m, joints)
        The points' values (lengths [m], rates [m/s], their derivatives [m/s^2], tensions
        [N] for a cable robot).

    """
    t = np.asarray(t, dtype=float)
    k = np.clip(np.searchsorted(knots, t, side='right') - 1, 0, len(knots) - 2)
    h = knots[k + 1] - knots[k]
    s = (t - knots[k]) / h
    y = quintic_hermite(s, h, position[k], velocity[k], acceleration[k], position[k + 1],
                        velocity[k + 1], acceleration[k + 1])
    return Between(y, effort[k] + s[:, None] * (effort[k + 1] - effort[k]))
