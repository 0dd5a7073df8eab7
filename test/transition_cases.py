"""Random transitions for the core tests, and their dense checks by direct solve (reference)."""

import math

from cspr_dynamic_traj.core import Ellipse, Limits, Robot
from cspr_dynamic_traj.core import transitions as tr
import numpy as np
from reference import random_center, random_robot, solve_tensions

DENSE = 20000
OPTIONS = tr.Options()
KINDS = ('start', 'stop', 'rescale_up', 'rescale_down', 'frequency_up', 'frequency_down',
         'move_center')


def dense(robot, segment, n=DENSE):
    """
    Extremes of an independent dense solve along a segment, each at n samples.

    Returns (min tension [N], its cable 1..3, its local time [s], max tension [N],
    max |p_ddot| [m/s^2], max cable speed [m/s]); tensions from reference.solve_tensions at
    the segment's p and a.
    """
    tau = np.linspace(0.0, segment.duration, n)
    kin = segment.local(tau)
    tensions = solve_tensions(robot.anchors, robot.mass, robot.gravity, kin.p, kin.a)
    k, cable = np.unravel_index(int(np.argmin(tensions)), tensions.shape)
    diff = kin.p[:, None, :] - robot.anchors[None]
    speed = np.abs(np.einsum('nij,nj->ni', diff, kin.v)) / np.linalg.norm(diff, axis=2)
    return (float(tensions[k, cable]), int(cable) + 1, float(tau[k]), float(tensions.max()),
            float(np.linalg.norm(kin.a, axis=1).max()), float(speed.max()))


def within_limits(robot, segment, n=DENSE, margin=0.0):
    """Whether the dense solve keeps every limit of the robot (tensions margin above the floor)."""
    low, _, _, high, accel, speed = dense(robot, segment, n)
    lim = robot.limits
    return (low >= lim.tension_min + margin and high <= lim.tension_max
            and accel <= lim.accel_max and speed <= lim.cable_speed_max)


def dense_window(robot, segment, tolerance, count=21, n=4000):
    """Return the lowest tension [N] of dense solves over durations [T, T (1 + tolerance)]."""
    durations = np.linspace(segment.duration, segment.duration * (1.0 + tolerance), count)
    return min(dense(robot, segment.with_duration(big_t), n)[0] for big_t in durations)


def tol(robot):
    """Return the numerical slack of a tension comparison [N]."""
    return 1e-8 * robot.mass * robot.gravity


def fig2():
    """Return the paper's Fig. 2 robot (unit mass) and circle, z up."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81)
    circle = Ellipse.from_geometric([-1, 1, -2], [1.2, 1.2], normal=[1, 2, -3])
    return robot, circle


def vectors(center, p_dc, p_ds):
    """Return the EllipseVectors of an ellipse shape about a centre."""
    return tr.State(0.0, np.asarray(center, float), np.asarray(p_dc, float),
                    np.asarray(p_ds, float), 1.0, 0.0, True).ellipse_vectors()


def admissible(robot, center, p_dc, p_ds):
    """(omega_min, omega_max) under the robot's limits, or None when empty or a point."""
    lo, hi, _ = tr.periodic_range(robot, vectors(center, p_dc, p_ds))
    return (lo, hi) if lo is not None and hi > lo else None


def random_case(rng, kind, preload=None, gravity=None, fractions=(0.1, 0.9),
                options=OPTIONS, limits=None):
    """
    Draw a robot, an ellipse and a transition of the kind; None when unusable.

    Returns (robot, planner) with planner() -> the planned Segment. preload: a range of
    fractions of m g for tension_min; gravity: overrides the robot's; fractions: where omega
    lies in the admissible range; limits: extra Limits keywords as fractions of m g (tension)
    or absolute (speed, acceleration).
    """
    anchors, mass, g = random_robot(rng)
    gravity = g if gravity is None else gravity
    anchors = anchors[rng.permutation(3)]
    level = float(rng.uniform(*preload)) * mass * gravity if preload else 0.0
    extra = dict(limits or {})
    if 'tension_max' in extra:
        extra['tension_max'] *= mass * gravity
    robot = Robot(anchors, mass, gravity, Limits(tension_min=level, **extra))
    center = random_center(rng, anchors, (1.0, 3.0))
    ellipse = Ellipse(center, rng.uniform(0.1, 0.8, 3), rng.uniform(-math.pi, math.pi, 3))
    p_dc, p_ds, center = ellipse.p_dc, ellipse.p_ds, np.array(ellipse.center)
    here = admissible(robot, center, p_dc, p_ds)
    if here is None:
        return None
    lo, hi = here
    psi = float(rng.uniform(0.0, 2.0 * math.pi))

    def pick(low, high):
        return low + float(rng.uniform(*fractions)) * (high - low)

    omega = pick(lo, hi)
    rest = tr.State(0.0, center, p_dc, p_ds, 0.0, psi, False)
    moving = tr.State(0.0, center, p_dc, p_ds, omega, psi, True)
    if kind == 'start':
        return robot, lambda: tr.plan_start(robot, rest, p_dc, p_ds, omega, options)
    if kind == 'stop':
        return robot, lambda: tr.plan_stop(robot, moving, options)
    if kind.startswith('rescale'):
        factor = float(rng.uniform(1.1, 1.5) if kind == 'rescale_up' else rng.uniform(0.4, 0.9))
        scaled = admissible(robot, center, factor * p_dc, factor * p_ds)
        if scaled is None or max(lo, scaled[0]) >= min(hi, scaled[1]):
            return None
        moving = tr.State(0.0, center, p_dc, p_ds, pick(max(lo, scaled[0]), min(hi, scaled[1])),
                          psi, True)
        return robot, lambda: tr.plan_rescale(robot, moving, factor, options)
    if kind.startswith('frequency'):
        u0, u1 = sorted(rng.uniform(0.05, 0.95, 2))
        omega_i, omega_f = lo + u0 * (hi - lo), lo + u1 * (hi - lo)
        if kind == 'frequency_down':
            omega_i, omega_f = omega_f, omega_i
        moving = tr.State(0.0, center, p_dc, p_ds, omega_i, psi, True)
        return robot, lambda: tr.plan_frequency(robot, moving, omega_f, options)
    target = center + rng.normal(0.0, 0.25, 3)
    there = admissible(robot, target, p_dc, p_ds)
    if there is None or max(lo, there[0]) >= min(hi, there[1]):
        return None
    moving = tr.State(0.0, center, p_dc, p_ds, pick(max(lo, there[0]), min(hi, there[1])), psi,
                      True)
    return robot, lambda: tr.plan_shift(robot, moving, target, options)


def random_segment(rng, kind, **kw):
    """Draw a random case (``random_case``) and plan it: (robot, segment), None if unusable."""
    case = random_case(rng, kind, **kw)
    if case is None:
        return None
    robot, planner = case
    try:
        return robot, planner()
    except tr.Infeasible:
        return None  # e.g. a range so narrow that no duration up to 600 s is safe


def first_cases(rng, kind, count, **kw):
    """Return the first count usable random cases of a kind: [(robot, segment)]."""
    out, attempts = [], 0
    while len(out) < count:
        attempts += 1
        assert attempts < 40 * count, f'only {len(out)} usable random cases of {kind}'
        case = random_case(rng, kind, **kw)
        if case is not None:
            out.append((case[0], case[1]()))
    return out
