"""The range under robot limits (numerical, to 1e-9 rad/s) against direct solves."""

import math

from cspr_dynamic_traj.core import check_periodic, Ellipse, Limits, Robot
from cspr_dynamic_traj.core.feasibility import full_check, hold_margin, limited_range
from cspr_dynamic_traj.core.feasibility import numerical_range
import numpy as np
import pytest
from reference import omega_interval, random_center, random_robot, solve_tensions


def _feasible_cases(seed, count):
    rng = np.random.default_rng(seed)
    while count:
        anchors, mass, gravity = random_robot(rng)
        ellipse = Ellipse(random_center(rng, anchors), rng.uniform(0, 1.5, 3),
                          rng.uniform(-3, 3, 3))
        robot = Robot(anchors, mass, gravity)
        if check_periodic(robot, ellipse).range_ok:
            count -= 1
            yield rng, robot, ellipse


def test_no_limits_coincide_with_the_paper_range():
    """With tension_min = 0 and no other limit the numerical range is eq. (27) to 1e-9."""
    for _, robot, ellipse in _feasible_cases(1, 60):
        check = check_periodic(robot, ellipse)
        # by direct solves, as for a preload; limited_range takes eq. (27) itself here
        limited = numerical_range(robot, ellipse)
        assert limited_range(robot, ellipse).omega_min == check.omega_min
        assert limited.omega_min == pytest.approx(check.omega_min, abs=1e-9)
        assert limited.omega_max == pytest.approx(check.omega_max, abs=1e-9)


def test_preload_range_matches_direct_solve():
    """tension_min > 0: both ends agree with dense direct solves to 1e-9 rad/s."""
    done = 0
    for rng, robot, ellipse in _feasible_cases(2, 80):
        level = float(rng.uniform(0.02, 0.3)) * robot.mass * robot.gravity
        limited = limited_range(robot.with_limits(Limits(level)), ellipse)
        w_lo, w_hi = omega_interval(robot.anchors, robot.mass, robot.gravity, ellipse.center,
                                    ellipse.amplitude, ellipse.phase, level=level)
        if w_hi <= max(w_lo, 0.0):
            assert limited.empty
            continue
        assert limited.omega_max == pytest.approx(math.sqrt(w_hi), abs=1e-9)
        assert limited.omega_min == pytest.approx(math.sqrt(max(w_lo, 0.0)), abs=1e-9)
        done += 1
    assert done >= 50


def test_tension_max_and_speed_limits_hold_inside_and_break_outside():
    """Just inside the limited range every limit holds; just outside one is broken."""
    for rng, robot, ellipse in _feasible_cases(3, 30):
        limits = Limits(0.05 * robot.mass * robot.gravity, 3.0 * robot.mass * robot.gravity,
                        float(rng.uniform(0.5, 3.0)))
        limited = limited_range(robot.with_limits(limits), ellipse)
        if limited.empty:
            continue
        psi = np.linspace(0, 2 * np.pi, 40001)
        p = ellipse.position(psi)
        rho_psi = np.einsum('nij,nj->ni', p[:, None, :] - robot.anchors,
                            ellipse.derivative(psi)) / np.linalg.norm(
                                p[:, None, :] - robot.anchors, axis=2)

        def ok(omega):
            tau = solve_tensions(robot.anchors, robot.mass, robot.gravity, p,
                                 -omega ** 2 * ellipse.displacement(psi))
            return (tau.min() >= limits.tension_min - 1e-9
                    and tau.max() <= limits.tension_max + 1e-9
                    and np.abs(omega * rho_psi).max() <= limits.cable_speed_max + 1e-9)

        lo, hi = limited.omega_min, limited.omega_max
        assert ok(lo + 1e-6 * (hi - lo)) and ok(hi - 1e-6 * (hi - lo))
        assert not ok(hi * 1.001)
        if lo > 1e-3:
            assert not ok(lo * 0.999)


def test_full_check_reports_limits():
    """full_check explains an omega outside the limited range, naming the binding limit."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81, Limits(1.0, 30.0, 2.0))
    ellipse = Ellipse.from_geometric([-1, 1, -2], [1.2, 1.2], normal=[1, 2, -3])
    report = full_check(robot, ellipse, 2.6)
    assert not report['feasible']
    assert report['reasons'][0]['condition'] == 'limits'
    assert 'cable_speed_max' in report['reasons'][0]['message']
    assert report['limited']['omega_max'] < 2.6


def test_accel_max_bounds_the_range():
    """accel_max caps omega at sqrt(accel_max / A), A the largest |p_d| of a dense sampling."""
    done = 0
    for rng, robot, ellipse in _feasible_cases(4, 40):
        check = check_periodic(robot, ellipse)
        psi = np.linspace(0.0, 2 * np.pi, 40001)
        reach = np.linalg.norm(ellipse.displacement(psi), axis=1).max()
        cap = 0.8 * check.omega_max ** 2 * reach
        limited = limited_range(robot.with_limits(Limits(accel_max=cap)), ellipse)
        if check.omega_min ** 2 * reach >= cap:
            assert limited.empty
            continue
        assert limited.binding_max == 'accel_max'
        assert limited.omega_max == pytest.approx(math.sqrt(cap / reach), rel=1e-8)
        assert limited.omega_min == pytest.approx(check.omega_min, abs=1e-9)
        done += 1
    assert done >= 30
    # the default limit leaves the paper's Fig. 2 range as it is
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, 9.81)
    circle = Ellipse.from_geometric([-1, 1, -2], [1.2, 1.2], normal=[1, 2, -3])
    assert limited_range(robot, circle).omega_max == pytest.approx(2.7130358, abs=1e-6)


def test_hold_margin_matches_dense_solve():
    """hold_margin: the lowest tension over a period minus tension_min, to 1e-5 m g."""
    for rng, robot, ellipse in _feasible_cases(6, 30):
        check = check_periodic(robot, ellipse)
        omega = check.omega_min + float(rng.uniform(0.1, 0.9)) * (check.omega_max -
                                                                  check.omega_min)
        level = 0.02 * robot.mass * robot.gravity
        limited = robot.with_limits(Limits(tension_min=level))
        psi = np.linspace(0, 2 * np.pi, 40001)
        tau = solve_tensions(robot.anchors, robot.mass, robot.gravity, ellipse.position(psi),
                             -omega ** 2 * ellipse.displacement(psi))
        got = hold_margin(limited, np.array(ellipse.center), ellipse.p_dc, ellipse.p_ds, omega)
        assert got == pytest.approx(tau.min() - level, abs=1e-5 * robot.mass * robot.gravity)
