"""Robot validation, the anchor plane and the static workspace, in any anchor order."""

import itertools
import math

from cspr_dynamic_traj.core import InvalidInput, Limits, Robot
from cspr_dynamic_traj.core.dynamics import cable_rates, tensions, trilaterate, Trilaterator
from cspr_dynamic_traj.core.robot import DEFAULT_ACCEL_MAX
import numpy as np
import pytest

ANCHORS = [[2.0, 1.0, 0.5], [-3.0, -2.0, 0.0], [-1.0, 3.0, 0.2]]


def test_any_anchor_order_gives_the_same_workspace():
    """Every anchor numbering agrees with the direct static solve (sigma absorbs it)."""
    rng = np.random.default_rng(0)
    points = rng.uniform([-4, -4, -3], [4, 4, 0.4], (500, 3))
    for order in itertools.permutations(range(3)):
        robot = Robot(np.array(ANCHORS)[list(order)], 1.0, 9.81)
        inside = robot.in_static_workspace(points)
        below = robot.height_above_plane(points) < 0
        for p, flag, under in zip(points, inside, below):
            if under:
                assert flag == bool(np.all(robot.static_tensions(p) > 0.0))


def test_static_tensions_balance_gravity():
    """Direct solve at rest: sum tau_i u_i = -m g."""
    robot = Robot(ANCHORS, 3.0, 9.81)
    p = np.array([-0.6, 0.6, -1.0])
    tau = robot.static_tensions(p)
    u = robot.anchors - p
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    np.testing.assert_allclose(tau @ u, [0, 0, 3.0 * 9.81], atol=1e-12)
    np.testing.assert_allclose(tensions(robot, p, np.zeros(3)), tau)


def test_cable_rates_are_length_derivatives():
    """Cable rates match finite differences of the lengths."""
    robot = Robot(ANCHORS, 1.0, 9.81)
    p, v, h = np.array([0.1, 0.2, -1.0]), np.array([0.3, -0.2, 0.5]), 1e-6
    rho = lambda q: np.linalg.norm(q - robot.anchors, axis=1)  # noqa: E731
    np.testing.assert_allclose(cable_rates(robot, p, v), (rho(p + h * v) - rho(p - h * v)) / 2e-6,
                               rtol=1e-7)


def test_trilaterator_matches_trilaterate_on_random_robots():
    rng = np.random.default_rng(7)
    for _ in range(200):
        anchors = rng.uniform(-3.0, 3.0, (3, 3))
        down = rng.normal(size=3)
        p = anchors.mean(axis=0) + rng.uniform(-2.0, 2.0, 3)
        lengths = np.linalg.norm(anchors - p, axis=1)
        fast = Trilaterator(anchors, down)(*lengths.tolist())
        np.testing.assert_allclose(fast, trilaterate(anchors, lengths, down), atol=1e-9)
    assert Trilaterator(np.eye(3), -np.ones(3))(0.1, 0.1, 0.1) is None  # the spheres miss


@pytest.mark.parametrize('anchors, problem', [
    ([[0, 0, 0], [1, 1, 1], [2, 2, 2]], 'collinear'),
    ([[0, 0, 0], [0, 0, 0], [1, 0, 0]], 'collinear'),
    ([[0, 0, 0], [1, 0, 0], [0, 0, 1]], 'vertical'),
    ([[0, 0, 0], [1, 0, 0]], 'shape'),
    ([[0, 0, 0], [1, 0, math.nan], [0, 1, 0]], 'non-finite'),
    ('abc', 'got'),
])
def test_bad_anchors(anchors, problem):
    """Collinear, coincident, vertical-plane, wrong-shape and NaN anchors are refused."""
    with pytest.raises(InvalidInput, match=problem) as err:
        Robot(anchors, 1.0, 9.81)
    assert err.value.field == 'anchors'


@pytest.mark.parametrize('mass, gravity, field', [
    (-1.0, 9.81, 'mass'), (0.0, 9.81, 'mass'), (1.0, -9.81, 'gravity'),
    (math.inf, 9.81, 'mass'), (1.0, 'g', 'gravity'), (True, 9.81, 'mass'),
])
def test_bad_mass_gravity(mass, gravity, field):
    """Non-positive or non-finite mass or gravity."""
    with pytest.raises(InvalidInput) as err:
        Robot(ANCHORS, mass, gravity)
    assert err.value.field == field


def test_limits():
    """Limits take 0/None/inf for no limit and refuse nonsense; accel_max is finite by default."""
    assert Limits().accel_max == DEFAULT_ACCEL_MAX == 50.0 and Limits().active
    ideal = Limits(accel_max=None)
    assert ideal.accel_max == math.inf and not ideal.active
    assert Limits(tension_max=0.0).tension_max == math.inf
    assert Limits(accel_max=0.0).accel_max == math.inf
    assert Limits(2.0, 100.0, 3.0).active and Limits(2.0, 100.0, 3.0).numerical
    assert not Limits().numerical
    for field, bad in (('tension_min', '2'), ('tension_max', '100'), ('accel_max', '5'),
                       ('accel_max', -1.0), ('accel_max', True)):
        with pytest.raises(InvalidInput, match=field):
            Limits(**{field: bad})
    with pytest.raises(InvalidInput, match='tension_min'):
        Limits(-1.0)
    with pytest.raises(InvalidInput, match='tension_max'):
        Limits(5.0, 4.0)
    with pytest.raises(InvalidInput, match='cable_speed_max'):
        Limits(cable_speed_max=-2.0)
