"""The paper's sufficient bounds (eqs. 31, 43, 52) and their preload extension, as certificates."""

import math

from cspr_dynamic_traj.core import bounds, check_periodic, Ellipse, Limits, Robot
from cspr_dynamic_traj.core import coefficients as co
from cspr_dynamic_traj.core import transitions as tr
from cspr_dynamic_traj.requests import robot_from_file
import numpy as np
import pytest
from transition_cases import dense, fig2, first_cases, KINDS, OPTIONS, random_case, tol
from transition_cases import vectors

CASES = 16
PRELOAD = (0.01, 0.05)


def _summary(ratios):
    q = np.percentile(ratios, [0, 50, 100]) if ratios else [math.nan] * 3
    return 'min {:.3g} median {:.3g} max {:.3g}'.format(*q)


@pytest.mark.parametrize('preload', [None, PRELOAD], ids=['taut', 'preload'])
@pytest.mark.parametrize('kind', KINDS)
def test_bound_is_a_certificate(kind, preload):
    """At the bound (and 1.5x it) every tension keeps tension_min; the bound is >= exact."""
    rng = np.random.default_rng(2018 + KINDS.index(kind) + (100 if preload else 0))
    ratios = []
    for robot, segment in first_cases(rng, kind, CASES, preload=preload):
        bound, exact = segment.report['bound'], segment.report['exact']
        if bound is None:
            continue
        for factor in (1.0, 1.5):
            low = dense(robot, segment.with_duration(factor * bound))[0]
            assert low >= robot.limits.tension_min - tol(robot), (kind, factor, bound, low)
        if exact is not None:
            assert bound >= exact
            ratios.append(bound / exact)
    print(f'\n{kind}: bound/exact over {len(ratios)} of {CASES}: {_summary(ratios)}')
    # the preload certificate exists for most ellipses at 1-5 % of m g
    assert len(ratios) >= 0.75 * CASES


def test_preload_factor_bounds_the_cable_angle():
    """H_i >= |D(p)| / (m rho_i) everywhere on the motion, and H_i <= N / m."""
    rng = np.random.default_rng(5)
    done = 0
    while done < 40:
        case = random_case(rng, 'move_center', preload=PRELOAD)
        if case is None:
            continue
        robot, planner = case
        segment = planner()
        done += 1
        ev = vectors(segment.center0, segment.p_dc, segment.p_ds)
        centers = (segment.center0, segment.center1)
        lam = np.linspace(0.0, 1.0, 41)[:, None, None]
        psi = np.linspace(0.0, 2 * math.pi, 361)[None, :, None]
        scale = np.linspace(0.0, 1.0, 11)[:, None, None, None]
        p = (segment.center0 + lam * (segment.center1 - segment.center0))[None] + scale * (
            segment.p_dc * np.sin(psi) + segment.p_ds * np.cos(psi))[None]
        p = p.reshape(-1, 3)
        w = robot.anchors[None, :, :] - p[:, None, :]
        det = np.abs(np.linalg.det(np.transpose(w, (0, 2, 1))))
        for i in range(3):
            h = bounds.preload_factor(robot, ev, 1.0, i, centers)
            actual = det / (robot.mass * np.linalg.norm(w[:, i], axis=1))
            assert actual.max() <= h * (1 + 1e-12), (i, actual.max(), h)
            assert h <= robot.normal_norm / robot.mass * (1 + 1e-12)


def test_fig2_ratios_and_ends_of_the_range():
    """Fig. 2: the start bound is loose (notes: 2.8x to 9.4x) and diverges at the range ends."""
    robot, circle = fig2()
    rest = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 0.0, 0.0, False)
    check = check_periodic(robot, circle)
    lo, hi = check.omega_min, check.omega_max
    ratios = []
    for omega in np.linspace(lo, hi, 9)[1:-1]:
        segment = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, omega, OPTIONS)
        ratios.append(segment.report['bound'] / segment.report['exact'])
        assert dense(robot, segment.with_duration(segment.report['bound']))[0] >= 0.0
    assert min(ratios) > 1.5 and max(ratios) < 40.0, ratios
    # loosest near the ends, as the paper says
    assert ratios[0] > ratios[3] and ratios[-1] > ratios[3]
    ev = rest.ellipse_vectors()
    for omega in (lo, hi):
        # eq. (43) diverges at the ends (rounding may leave it finite but astronomic), while
        # the exact minimum stays bounded, as the paper says
        assert bounds.ramp_bound(robot, ev, omega, 0.0, 1.0, 'quintic') > 1e9
        at_end = tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, omega, OPTIONS)
        exact = at_end.report['exact']
        assert 1.0 < exact < 10.0
        assert dense(robot, at_end.with_duration(exact))[0] >= -tol(robot)
        assert dense(robot, at_end.with_duration(0.97 * exact))[0] < 0.0
        with pytest.raises(tr.Infeasible, match='no finite duration'):
            tr.plan_start(robot, rest, circle.p_dc, circle.p_ds, omega, tr.Options(mode='bound'))
    print('\nFig. 2 start bound/exact across the range:', np.round(ratios, 2).tolist())


def test_frequency_bound_is_eq31():
    """At the frequency bound, the peak psi_ddot of the law equals psi_ddot_max (eq. 31)."""
    robot, circle = fig2()
    moving = tr.State(0.0, np.array(circle.center), circle.p_dc, circle.p_ds, 2.0, 0.3, True)
    for law in ('quintic', 'lspb'):
        segment = tr.plan_frequency(robot, moving, 2.5, tr.Options(frequency_law=law))
        bound = segment.report['bound']
        tau = np.linspace(0.0, bound, 100001)
        psi = segment.with_duration(bound).local(tau).psi
        psi_ddot = np.gradient(np.gradient(psi, tau), tau)
        assert np.max(np.abs(psi_ddot)) == pytest.approx(segment.report['psi_ddot_max'],
                                                         rel=1e-3)
        assert segment.report['range'] == pytest.approx([1.3659339, 2.7130358], abs=1e-6)


def _lab_demo_steps():
    """Plan the demo's steps on config/lab_robot.yaml (config/lab_demo.yaml), in order."""
    robot = robot_from_file('config/lab_robot.yaml')
    ellipse = Ellipse([0.0, 0.0, 1.5], [1.1, 0.9, 0.25], [0.0, math.pi / 2, 0.6])
    rest = tr.State(0.0, np.array(ellipse.center), ellipse.p_dc, ellipse.p_ds, 0.0, 0.0,
                    False)
    lo, hi, _ = tr.periodic_range(robot, rest.ellipse_vectors())
    med, sup, inf = (lo + f * (hi - lo) for f in (0.5, 0.8, 0.2))
    segments = [tr.plan_start(robot, rest, ellipse.p_dc, ellipse.p_ds, med, OPTIONS)]
    for omega in (sup, inf, med):
        segments.append(tr.plan_frequency(robot, tr.end_state(segments[-1]), omega, OPTIONS))
    segments.append(tr.plan_shift(robot, tr.end_state(segments[-1]),
                                  np.array([0.1, -0.1, 1.4]), OPTIONS))
    segments.append(tr.plan_stop(robot, tr.end_state(segments[-1]), OPTIONS))
    return robot, segments


def test_lab_demo_steps_have_a_finite_preload_certificate():
    """Every demo step on the 2 N preload robot has a finite bound, and it holds."""
    robot, segments = _lab_demo_steps()
    assert robot.limits.tension_min == 2.0
    for segment in segments:
        bound = segment.report['bound']
        assert bound is not None and math.isfinite(bound), segment.kind
        assert bound >= segment.report['bound_paper'] > 0.0
        low = dense(robot, segment.with_duration(bound))[0]
        assert low >= robot.limits.tension_min - tol(robot), (segment.kind, bound, low)


def test_no_certificate_at_the_end_of_the_preload_range():
    """At the end of the range under tension_min no bound certifies the preload (inf)."""
    robot = robot_from_file('config/lab_robot.yaml')
    ellipse = Ellipse([0.0, 0.0, 1.5], [1.1, 0.9, 0.25], [0.0, math.pi / 2, 0.6])
    ev = co.EllipseVectors(ellipse.center, tuple(ellipse.p_dc), tuple(ellipse.p_ds))
    taut = robot.with_limits(Limits(tension_min=2.0, accel_max=None))
    lo, hi, _ = tr.periodic_range(taut, ev)
    assert math.isinf(bounds.ramp_bound(taut, ev, hi, 1.0, 0.0, 'quintic'))
    mid = 0.5 * (lo + hi)
    assert math.isfinite(bounds.ramp_bound(taut, ev, mid, 1.0, 0.0, 'quintic'))
    # without the preload the paper's own bound is finite a little inside the range end
    ideal = Robot(robot.anchors, robot.mass, robot.gravity, Limits(accel_max=None))
    assert math.isfinite(bounds.ramp_bound(ideal, ev, hi, 1.0, 0.0, 'quintic'))
