"""The robot-state watch on a fake clock: known at once, adopted, unsafe, assumed."""

from cspr_dynamic_traj.core import Ellipse
from cspr_dynamic_traj.core import transitions as tr
from cspr_dynamic_traj.core.errors import Infeasible
from cspr_dynamic_traj.core.robot import default_rest_position
from cspr_dynamic_traj.requests import robot_from_file
from cspr_dynamic_traj.state_watch import CONFIRMATIONS, REST_DWELL, RobotStateWatch
import numpy as np
import pytest


@pytest.fixture
def robot():
    return robot_from_file('config/lab_robot.yaml')


def _watch(robot, timeout=3.0):
    return RobotStateWatch(robot, default_rest_position(robot.anchors), True, timeout, 100.0)


def test_default_rest_is_under_the_centroid_a_metre_below_the_lowest_anchor(robot):
    """The one default both nodes use, in the static workspace."""
    rest = default_rest_position(robot.anchors)
    np.testing.assert_allclose(rest, [0.0, 0.0, 1.9], atol=1e-12)
    assert bool(robot.in_static_workspace(rest))


def test_a_robot_at_rest_where_the_generator_says_is_known_at_once(robot):
    """A few consecutive measurements at rest_position: known, nothing adopted, INFO."""
    watch = _watch(robot)
    rest = watch.rest + [0.002, -0.001, 0.0]
    for k in range(CONFIRMATIONS - 1):
        assert watch.observe(rest, 0.0, 100.0 + 0.001 * k) is None
        assert watch.state == 'unknown' and not watch.known
    change = watch.observe(rest, 0.0, 100.0 + 0.001 * CONFIRMATIONS)
    assert change.state == 'known' and change.level == 'info' and change.adopt is None
    assert watch.known and 'rests where the generator says' in watch.detail
    assert watch.may_stream(100.01, lambda: (0, 0)) == (True, None)


def test_a_moving_sample_between_restarts_the_count(robot):
    """At home, moving, at home: the count starts again; moving is unsafe, an ERROR."""
    watch = _watch(robot)
    home = watch.rest
    watch.observe(home, 0.0, 100.0)
    watch.observe(home, 0.0, 100.001)
    change = watch.observe(home, 0.2, 100.002)
    assert change.state == 'unsafe' and change.level == 'error' and 'moves' in change.detail
    assert watch.may_stream(100.003, lambda: (1, 1)) == (False, None)
    for k in range(CONFIRMATIONS - 1):
        watch.observe(home, 0.0, 100.003 + 0.001 * k)
    assert watch.state == 'unsafe'
    assert watch.observe(home, 0.0, 100.01).state == 'known'


def test_a_robot_at_rest_elsewhere_is_adopted_after_the_dwell(robot):
    """Elsewhere in the static workspace: adopted after REST_DWELL, with the point."""
    watch = _watch(robot)
    elsewhere = np.array([0.1, -0.1, 1.4])
    assert watch.observe(elsewhere, 0.0, 100.0) is None
    assert watch.observe(elsewhere, 0.0, 100.0 + 0.9 * REST_DWELL) is None
    change = watch.observe(elsewhere, 0.0, 100.0 + REST_DWELL)
    assert change.state == 'known' and change.detail.startswith('adopted the robot at rest')
    np.testing.assert_array_equal(change.adopt, elsewhere)
    assert watch.observe(watch.rest, 0.0, 101.0) is None  # known: nothing more changes


def test_a_robot_resting_below_tension_min_is_adopted_with_a_warning_and_cannot_start(robot):
    """Inside the static workspace, a cable under the preload: held there, WARN, no start."""
    point = np.array([1.0994, 0.2052, 1.7526])  # where a killed generator's robot rested
    tensions = robot.static_tensions(point)
    assert bool(robot.in_static_workspace(point)) and tensions.min() < robot.limits.tension_min
    watch = _watch(robot)
    watch.observe(point, 0.0, 100.0)
    change = watch.observe(point, 0.0, 100.0 + REST_DWELL)
    assert change.state == 'known' and change.level == 'warn' and watch.known
    np.testing.assert_array_equal(change.adopt, point)
    assert f'cable 3 holds {tensions[2]:.3g} N, below tension_min 2 N' in change.detail
    ellipse = Ellipse.from_vectors(point, [0.3, 0.0, 0.0], [0.0, 0.3, 0.1])
    rest = tr.State(0.0, point, np.zeros(3), np.zeros(3), 0.0, 0.0, False)
    with pytest.raises(Infeasible, match=r'start: the robot rests at .* below tension_min'):
        tr.start_segments(robot, rest, ellipse, 2.26, tr.Options())
    home = _watch(robot)
    for k in range(CONFIRMATIONS):
        change = home.observe(home.rest, 0.0, 100.0 + 0.001 * k)
    assert change.level == 'info' and 'tension_min' not in change.detail


def test_outside_the_static_workspace_is_unsafe(robot):
    """Resting outside the static workspace: unsafe, nothing streams."""
    watch = _watch(robot)
    change = watch.observe(np.array([2.0, 0.0, 1.5]), 0.0, 100.0)
    assert change.state == 'unsafe' and 'outside the static workspace' in change.detail
    assert watch.may_stream(200.0, lambda: (1, 0))[0] is False


def test_no_robot_for_state_timeout_is_assumed_at_rest_with_a_warning(robot):
    """Silent peers for state_timeout: stream allowed with one WARN; motion still waits."""
    watch = _watch(robot, timeout=3.0)
    assert watch.may_stream(100.5, lambda: (0, 0)) == (False, None)  # nobody listens
    assert watch.may_stream(101.0, lambda: (1, 0)) == (False, None)  # a subscriber came
    assert watch.may_stream(103.9, lambda: (1, 0)) == (False, None)
    allowed, change = watch.may_stream(104.1, lambda: (1, 0))
    assert allowed and change.level == 'warn' and 'assumed a fresh robot' in change.detail
    assert watch.assumed and not watch.known
    watch.streamed = True
    assert watch.may_stream(104.2, lambda: (1, 0)) == (True, None)
    # the robot shows up where the rest setpoints put it: known
    assert watch.observe(watch.rest, 0.0, 105.0).state == 'known'


def test_a_measurement_that_arrived_stops_the_timeout_assumption(robot):
    """A robot that spoke (even unsafe) is never assumed fresh."""
    watch = _watch(robot, timeout=0.5)
    watch.observe(np.array([0.1, -0.1, 1.4]), 0.3, 100.0)
    assert watch.may_stream(200.0, lambda: (1, 1)) == (False, None)


def test_not_required_streams_at_once(robot):
    """require_state false: known for planning and streaming from the start."""
    watch = RobotStateWatch(robot, default_rest_position(robot.anchors), False, 3.0, 0.0)
    assert watch.known and watch.may_stream(0.0, lambda: (0, 0)) == (True, None)
