"""Closed forms of Secs. 2-4 against a direct solve of Newton's law on random robots."""

import math

from cspr_dynamic_traj.core import check_batch, check_periodic, Ellipse, natural_frequency, Robot
from cspr_dynamic_traj.core.feasibility import min_tension
import numpy as np
import pytest
from reference import omega_interval, random_center, random_robot, solve_tensions

N_ROBOTS = 240
G = 9.81


def _cases(seed=2018, count=N_ROBOTS):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        anchors, mass, gravity = random_robot(rng)
        center = random_center(rng, anchors)
        if rng.uniform() < 0.12:
            # outside the footprint: beyond a vertex, away from the centroid
            center[:2] += 1.5 * (anchors[int(rng.integers(3)), :2] - anchors[:, :2].mean(0))
        amplitude = rng.uniform(0.0, 1.8, 3) * rng.choice([0.0, 1.0, 1.0, 1.0], 3)
        if not amplitude.any():
            amplitude[0] = 0.7
        phase = rng.uniform(-math.pi, math.pi, 3)
        yield anchors, mass, gravity, center, amplitude, phase


def _reference(anchors, mass, gravity, ellipse):
    return omega_interval(anchors, mass, gravity, ellipse.center, ellipse.amplitude,
                          ellipse.phase)


def test_fig2_example():
    """The paper's Fig. 2 circle: range about [1.366, 2.713], omega_n = sqrt(g / 2)."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, G)
    ellipse = Ellipse.from_geometric([-1, 1, -2], [1.2, 1.2], normal=[1, 2, -3])
    check = check_periodic(robot, ellipse)
    assert check.feasible
    assert check.omega_n == pytest.approx(math.sqrt(G / 2.0), rel=1e-12)
    assert check.omega_min == pytest.approx(1.366, abs=5e-4)
    assert check.omega_max == pytest.approx(2.713, abs=5e-4)
    w_lo, w_hi = _reference(robot.anchors, 1.0, G, ellipse)
    assert check.omega_min == pytest.approx(math.sqrt(w_lo), rel=1e-6)
    assert check.omega_max == pytest.approx(math.sqrt(w_hi), rel=1e-6)


def test_closed_forms_match_direct_solve_on_random_robots():
    """eqs. (24)-(27) agree with dense direct solves to 1e-6 on the range ends."""
    tally = {'feasible': 0, 'empty': 0, 'plane': 0, 'zero_min': 0, 'workspace': 0}
    order = np.random.default_rng(1)
    for anchors, mass, gravity, center, amplitude, phase in _cases():
        anchors = anchors[order.permutation(3)]
        robot = Robot(anchors, mass, gravity)
        ellipse = Ellipse(center, amplitude, phase)
        check = check_periodic(robot, ellipse)
        if not check.below_plane:
            tally['plane'] += 1
            assert any(r.condition == 'plane' for r in check.reasons)
            continue
        w_lo, w_hi = _reference(anchors, mass, gravity, ellipse)
        if not check.in_workspace:
            tally['workspace'] += 1
            assert not check.feasible and check.reasons[0].condition == 'static_workspace'
            assert w_lo > w_hi or w_hi <= 0.0
        elif check.range_ok:
            tally['feasible'] += 1
            assert math.sqrt(w_hi) == pytest.approx(check.omega_max, rel=1e-6)
            if w_lo <= 0.0:
                tally['zero_min'] += 1
                assert check.omega_min == 0.0
            else:
                assert math.sqrt(w_lo) == pytest.approx(check.omega_min, rel=1e-6)
            assert check.omega_min <= check.omega_n <= check.omega_max
        else:
            tally['empty'] += 1
            assert w_lo > w_hi or w_hi <= 0.0
    assert tally['feasible'] >= 150 and tally['plane'] >= 5 and tally['workspace'] >= 10, tally
    assert tally['zero_min'] >= 3, tally
    print(tally)


def test_tensions_inside_and_outside_the_range():
    """Just inside the range every solved tension is positive; just outside one is negative."""
    checked = 0
    for anchors, mass, gravity, center, amplitude, phase in _cases(seed=7, count=90):
        robot = Robot(anchors, mass, gravity)
        ellipse = Ellipse(center, amplitude, phase)
        check = check_periodic(robot, ellipse)
        if not check.range_ok or check.omega_min == 0.0:
            continue
        psi = np.linspace(0.0, 2 * np.pi, 20000)
        p = ellipse.position(psi)
        for omega, sign in ((check.omega_min * 1.001, 1), (check.omega_max * 0.999, 1),
                            (check.omega_min * 0.99, -1), (check.omega_max * 1.01, -1)):
            acc = -omega ** 2 * ellipse.displacement(psi)
            tau = solve_tensions(anchors, mass, gravity, p, acc)
            assert (tau.min() > 0.0) == (sign > 0), (omega, tau.min())
            assert check_periodic(robot, ellipse, omega).feasible == (sign > 0)
        checked += 1
    assert checked >= 30


def test_natural_frequency_tensions_are_k_rho():
    """At omega_n the solved tensions are k_i rho_i for any amplitude (eq. 17)."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        anchors, mass, gravity = random_robot(rng)
        center = random_center(rng, anchors)
        omega_n, k = natural_frequency(Robot(anchors, mass, gravity), center)
        ellipse = Ellipse(center, rng.uniform(0, 0.5, 3), rng.uniform(-3, 3, 3))
        if not check_periodic(Robot(anchors, mass, gravity), ellipse).below_plane:
            continue
        psi = np.linspace(0, 2 * np.pi, 50)
        p = ellipse.position(psi)
        tau = solve_tensions(anchors, mass, gravity, p, -omega_n ** 2 * ellipse.displacement(psi))
        rho = np.linalg.norm(p[:, None, :] - anchors[None], axis=2)
        np.testing.assert_allclose(tau, np.array(k) * rho, rtol=1e-9)
        assert min(k) > 0.0


def test_horizontal_anchors_natural_frequency():
    """With anchors at one height, omega_n = sqrt(g / h) (Sec. 4)."""
    robot = Robot([[1, 0, 3], [-1, 1, 3], [-1, -1, 3]], 2.0, G)
    omega_n, _ = natural_frequency(robot, [0.0, 0.0, 1.0])
    assert omega_n == pytest.approx(math.sqrt(G / 2.0), rel=1e-12)


def test_degenerate_alpha_zero():
    """An ellipse in the plane through C, A_j, A_k: alpha_i = 0 and cable i needs no bound."""
    rng = np.random.default_rng(11)
    seen = 0
    for _ in range(80):
        anchors, mass, gravity = random_robot(rng)
        robot = Robot(anchors, mass, gravity)
        center = random_center(rng, anchors)
        i = int(rng.integers(3))
        j, k = (i + 1) % 3, (i + 2) % 3
        u = anchors[j] - center
        v = anchors[k] - center
        u, v = 0.3 * u / np.linalg.norm(u), 0.25 * v / np.linalg.norm(v)
        ellipse = Ellipse.from_vectors(center, u, v)
        check = check_periodic(robot, ellipse)
        if not check.range_ok:
            continue
        assert check.cables[i].degenerate
        assert check.cables[i].omega_max == math.inf
        w_lo, w_hi = _reference(anchors, mass, gravity, ellipse)
        assert math.sqrt(w_hi) == pytest.approx(check.omega_max, rel=1e-6)
        seen += 1
    assert seen >= 20


def test_plane_crossing_rejected():
    """A thin, steep anchor triangle: an ellipse crossing the plane is rejected (eq. 12)."""
    robot = Robot([[0, 0, 3], [2, 0.1, 0], [2, -0.1, 0.2]], 1.0, G)
    ellipse = Ellipse([1.5, 0.0, 0.5], [0.8, 0.1, 0.3], [0, 1, 2])
    check = check_periodic(robot, ellipse, 2.0)
    assert not check.feasible
    assert check.reasons[0].condition == 'plane'
    assert 'above the anchor plane' in check.reasons[0].message


@pytest.mark.parametrize('gap, feasible', [(0.0, False), (1e-12, False), (1e-6, True)])
def test_tangent_ellipse_is_infeasible(gap, feasible):
    """A vertical circle touching the plane within 1e-9 of its reach: infeasible, say so."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, G)
    depth = 0.3
    radius = depth * (1.0 - gap)
    ellipse = Ellipse.from_geometric([-1, 1, -depth], [radius, radius], normal=[1, 0, 0])
    check = check_periodic(robot, ellipse, 2.0)
    batch = check_batch(robot, [ellipse.center], [ellipse.amplitude], [ellipse.phase])
    assert check.below_plane is feasible and bool(batch.code[0] != 1) is feasible
    assert check.plane_clearance == pytest.approx(depth * gap, abs=1e-15)
    if not feasible:
        reason = check.reasons[0]
        assert reason.condition == 'plane' and not check.range_ok
        assert 'touches the anchor plane' in reason.message and '1e-09' in reason.message
        assert 'only omega_n' in reason.message


def test_centre_outside_workspace_names_the_cable():
    """A centre projecting outside the triangle: infeasible, naming the cable and the margin."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, G)
    check = check_periodic(robot, Ellipse([5.0, 5.0, -2.0], [0.1, 0.1, 0.0], [0, 1.5, 0]))
    assert not check.feasible
    assert {r.condition for r in check.reasons} == {'static_workspace'}
    assert all(r.cable in (1, 2, 3) and r.value < 0 for r in check.reasons)


def test_omega_outside_message_has_numbers():
    """The verdict names omega and the range."""
    robot = Robot([[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], 1.0, G)
    ellipse = Ellipse.from_geometric([-1, 1, -2], [1.2, 1.2], normal=[1, 2, -3])
    check = check_periodic(robot, ellipse, 3.1)
    assert not check.feasible
    assert 'omega 3.1 rad/s is outside the admissible range [1.36593, 2.71304]' \
        in check.reasons[0].message


def test_batch_matches_scalar():
    """check_batch gives the scalar results on every ellipse of a mixed batch."""
    rng = np.random.default_rng(5)
    anchors, mass, gravity = random_robot(rng)
    robot = Robot(anchors, mass, gravity)
    n = 3000
    centers = np.array([random_center(rng, anchors, (0.2, 3.0)) for _ in range(n)])
    centers[::17, :2] += 5.0
    amplitude = rng.uniform(0, 2.5, (n, 3))
    phase = rng.uniform(-3, 3, (n, 3))
    omega = rng.uniform(0.5, 4.0, n)
    batch = check_batch(robot, centers, amplitude, phase, omega)
    ranges = check_batch(robot, centers, amplitude, phase)
    codes = set()
    for m in range(n):
        check = check_periodic(robot, Ellipse(centers[m], amplitude[m], phase[m]), omega[m])
        assert batch.feasible[m] == check.feasible
        assert ranges.feasible[m] == check.range_ok
        if check.range_ok:
            assert batch.omega_min[m] == pytest.approx(check.omega_min, rel=1e-12, abs=1e-12)
            assert batch.omega_max[m] == pytest.approx(check.omega_max, rel=1e-12)
        codes.add(int(batch.code[m]))
    assert codes == {0, 1, 2, 3, 4} or len(codes) >= 4, codes


def test_min_tension_at_omega_matches_dense_solve():
    """min_tension [N] equals the dense direct solve's minimum to 1e-6."""
    rng = np.random.default_rng(9)
    done = 0
    for anchors, mass, gravity, center, amplitude, phase in _cases(seed=9, count=40):
        robot = Robot(anchors, mass, gravity)
        ellipse = Ellipse(center, amplitude, phase)
        check = check_periodic(robot, ellipse)
        if not check.range_ok:
            continue
        omega = rng.uniform(check.omega_min, check.omega_max)
        value, cable, psi = min_tension(robot, ellipse, omega)
        grid = np.linspace(0, 2 * np.pi, 200001)
        tau = solve_tensions(anchors, mass, gravity, ellipse.position(grid),
                             -omega ** 2 * ellipse.displacement(grid))
        assert value == pytest.approx(tau.min(), rel=1e-6, abs=1e-9)
        assert cable == int(np.argmin(tau.min(axis=0))) + 1
        done += 1
    assert done >= 25
