"""
The simulated drive without ROS, at rest from its first moment, on a fake clock.

It is stepped by a trajectory (``Drive.step_along``), by queued setpoints on the wall clock
(``SetpointScheduler``) and by stamps (``Lockstep``); the clock is an integer the test moves.
"""

from cspr_dynamic_traj.sim.drive import Drive
from cspr_dynamic_traj.sim.follower import Follower
from cspr_dynamic_traj.sim.lockstep import Lockstep
from cspr_dynamic_traj.sim.physics import CableParams, ServoParams
from cspr_dynamic_traj.sim.setpoint_scheduler import SetpointScheduler
from cspr_dynamic_traj.sim.setpoints import Setpoint
import numpy as np
import pytest
from trajectories import lab_plan, message_times, NS, plan_points, points

ORIGIN = 1000 * NS
PERIOD = NS // 1000
CABLE = CableParams(5.0e4, 10.0)  # config/lab_robot.yaml


@pytest.fixture(scope='module')
def lab():
    """Return the lab robot and the plan start, stop on the lab ellipse (ends at rest)."""
    return lab_plan()


def drive_at(robot, p0, origin=ORIGIN) -> Drive:
    """Return a 1 kHz drive of the lab robot at rest at p0."""
    return Drive(robot, CABLE, ServoParams(), PERIOD, 10, 'verlet', p0, origin)


def test_the_drive_is_at_rest_where_asked_and_refuses_a_point_it_cannot_hold(lab):
    """Static tensions at p0 from the first moment; outside the static workspace, ValueError."""
    robot, plan = lab
    p0 = plan.segments[0].center0
    drive = drive_at(robot, p0)
    assert drive.sim_time_ns == ORIGIN and drive.rest.stamp_ns == ORIGIN
    assert np.allclose(drive.sim.tensions, robot.static_tensions(p0), rtol=1e-9)
    assert np.allclose(drive.rest.rho, np.linalg.norm(robot.anchors - p0, axis=1), atol=0.0)
    with pytest.raises(ValueError, match='outside the static workspace'):
        drive_at(robot, [2.5, 0.0, 1.5])


def test_step_along_advances_whole_periods_to_the_clock_within_a_budget(lab):
    """Periods end on the grid, never past the clock, at most max_periods a call."""
    robot, plan = lab
    drive = drive_at(robot, plan.segments[0].center0)
    rest = Follower(drive.rest.rho, drive.rest.tau, ORIGIN, 1e-4)
    assert drive.step_along(rest.sample, ORIGIN + PERIOD - 1, 100) == 0
    assert drive.step_along(rest.sample, ORIGIN + 7 * PERIOD + 5, 100) == 7
    assert drive.sim_time_ns == ORIGIN + 7 * PERIOD
    assert drive.step_along(rest.sample, ORIGIN + 500 * PERIOD, 100) == 100
    assert drive.step_along(rest.sample, ORIGIN + 500 * PERIOD, 1000) == 393
    assert np.linalg.norm(drive.sim.position - plan.segments[0].center0) < 1e-9


def test_a_trajectory_is_followed_to_rest_taut_as_lockstep_setpoints_are(lab):
    """
    The plan as one trajectory, and as lockstep setpoints: the same physics; at rest, taut.

    The trajectory holds the 1 kHz grid and is stepped period by period; the setpoints are
    the same grid.  No slack, and a second after the plan's end the robot is at rest.
    """
    robot, plan = lab
    p0 = plan.segments[0].center0
    values = plan_points(robot, plan, message_times(0.0, plan.end_time, 1000.0, 1.0, None))
    values['tau'] = np.maximum(values['tau'], 0.0)
    follow = drive_at(robot, p0)
    follower = Follower(follow.rest.rho, follow.rest.tau, ORIGIN, 1e-4)
    assert follower.offer(points(values, ORIGIN), ORIGIN) is None
    end = ORIGIN + round((plan.end_time + 1.0) * NS)
    while follow.step_along(follower.sample, end, 1000):
        pass
    step = drive_at(robot, p0)
    lockstep = Lockstep(step)
    for k, t in enumerate(values['t']):
        sp = Setpoint(ORIGIN + round(t * NS), tuple(values['rho'][k]), tuple(values['rate'][k]),
                      tuple(values['tau'][k]))
        if k == 0:
            lockstep.start(sp)
        else:
            lockstep.advance(sp, lockstep.admit(sp)[0])
    assert step.sim_time_ns == ORIGIN + round(values['t'][-1] * NS)
    a, b = follow.sim.stats, step.sim.stats
    print(f'\ntrajectory: {a.slack_event_count} slack events, tensions {min(a.min_tension):.3f}'
          f'-{max(a.max_tension):.3f} N, max position error {a.max_position_error * 1e3:.3f} mm')
    assert a.slack_event_count == 0 and min(a.min_tension) > 1.0
    assert a.max_position_error < 1e-3
    assert np.allclose(a.min_tension, b.min_tension, rtol=1e-9)
    assert np.allclose(a.max_tension, b.max_tension, rtol=1e-9)
    # The second after the plan's end: at rest, taut, where the plan ends.
    end_point = plan.sample(plan.end_time).p[0]
    assert np.linalg.norm(follow.sim.position - end_point) < 1e-4
    assert np.linalg.norm(follow.sim.velocity) < 1e-3
    assert np.all(follow.sim.tensions > 1.0)


def _setpoint(drive: Drive, stamp_ns: int, rate=(0.0, 0.0, 0.0)) -> Setpoint:
    return Setpoint(stamp_ns, drive.rest.rho, rate, drive.rest.tau)


def test_setpoints_take_effect_at_their_stamps_behind_the_clock(lab):
    """Queued by stamp (a newer copy replaces one), in force at its stamp; late ones at once."""
    robot, plan = lab
    drive = drive_at(robot, plan.segments[0].center0)
    scheduler = SetpointScheduler(drive, 100 * PERIOD, 2 * PERIOD, 100 * PERIOD)
    assert scheduler.command == drive.rest
    for k in (3, 1, 2, 2):
        scheduler.schedule(_setpoint(drive, ORIGIN + k * PERIOD))
    assert [p.stamp_ns for p in scheduler.pending] == [ORIGIN + k * PERIOD for k in (1, 2, 3)]
    scheduler.advance(ORIGIN + 2 * PERIOD)
    assert drive.sim_time_ns == ORIGIN + 2 * PERIOD
    assert scheduler.command.stamp_ns == ORIGIN + 2 * PERIOD
    assert [p.stamp_ns for p in scheduler.pending] == [ORIGIN + 3 * PERIOD]
    scheduler.schedule(_setpoint(drive, ORIGIN + PERIOD))  # behind the physics: late
    assert scheduler.late == 1 and scheduler.command.stamp_ns == ORIGIN + PERIOD
    assert scheduler.stale(_setpoint(drive, ORIGIN + PERIOD)) == 0
    assert scheduler.stale(_setpoint(drive, ORIGIN + 4 * PERIOD)) is None


def test_with_nothing_queued_the_physics_waits_then_holds_and_the_ramp_is_bounded(lab):
    """Two periods of patience, then the command in force, ramped by its rate for 0.1 s only."""
    robot, plan = lab
    drive = drive_at(robot, plan.segments[0].center0)
    scheduler = SetpointScheduler(drive, 100 * PERIOD, 2 * PERIOD, 100 * PERIOD)
    scheduler.advance(ORIGIN + 2 * PERIOD)
    assert drive.sim_time_ns == ORIGIN, 'waits for a setpoint up to two periods'
    scheduler.advance(ORIGIN + 3 * PERIOD)
    assert drive.sim_time_ns == ORIGIN + 3 * PERIOD
    scheduler.command = _setpoint(drive, ORIGIN, rate=(0.01, 0.0, -0.01))
    rho, rate = scheduler.command_at(ORIGIN + 50 * PERIOD)
    assert rate == (0.01, 0.0, -0.01)
    assert rho[0] == pytest.approx(drive.rest.rho[0] + 0.0005)
    rho, rate = scheduler.command_at(ORIGIN + 10 * NS)
    assert rate == (0.0, 0.0, 0.0)
    assert rho[0] == pytest.approx(drive.rest.rho[0] + 0.001), 'frozen after 0.1 s of ramp'


def test_lockstep_steps_by_stamps_and_resynchronises_after_a_jump(lab):
    """The first stamp is the time base; a jump is refused, then the stream is followed."""
    robot, plan = lab
    drive = drive_at(robot, plan.segments[0].center0, origin=5 * NS)
    lockstep = Lockstep(drive)
    lockstep.start(_setpoint(drive, ORIGIN))
    assert drive.sim_time_ns == ORIGIN
    sp = _setpoint(drive, ORIGIN + 2 * PERIOD)
    lockstep.advance(sp, lockstep.admit(sp)[0])
    assert drive.sim_time_ns == ORIGIN + 2 * PERIOD and drive.sim.time == pytest.approx(0.002)
    jump = _setpoint(drive, ORIGIN + 5 * NS)
    assert lockstep.admit(jump).kind == 'stamp'
    after = _setpoint(drive, ORIGIN + 5 * NS + PERIOD)
    step, skipped = lockstep.admit(after)
    assert (step, skipped) == (PERIOD, 5 * NS - 2 * PERIOD)
    lockstep.advance(after, step)
    assert drive.sim_time_ns == ORIGIN + 5 * NS + PERIOD
    assert drive.sim.time == pytest.approx(0.003)


def test_starved_periods_count_the_periods_a_moving_robot_had_no_trajectory(lab):
    """
    A trajectory that ends at rest leaves no starved period; one cut while moving does.

    Starved: a period past the end of the trajectory in force while the mass moves faster
    than REST_SPEED.  The whole plan (start, stop) ends at rest; the same plan cut where
    the ramp-up ends, at full speed, ends moving, and the held last point leaves the mass
    swinging.
    """
    robot, plan = lab
    p0 = plan.segments[0].center0
    full_speed = plan.segments[1].t_end
    counts = {}
    for label, end in (('to rest', plan.end_time), ('cut while moving', full_speed)):
        values = plan_points(robot, plan, message_times(0.0, end, 1000.0, 1.0, None))
        drive = drive_at(robot, p0)
        follower = Follower(drive.rest.rho, drive.rest.tau, ORIGIN, 1e-4)
        assert follower.offer(points(values, ORIGIN), ORIGIN) is None
        stop = ORIGIN + round((end + 1.0) * NS)
        while drive.step_along(follower.sample, stop, 1000, follower.end_ns):
            pass
        counts[label] = drive.starved_periods
    print(f'\nstarved periods: {counts}')
    assert counts['to rest'] == 0
    assert counts['cut while moving'] >= 100  # the mass swings for far more than 0.1 s


def test_a_drive_stalled_mid_motion_catches_up_along_the_trajectory(lab):
    """
    A follower's physics 1.5 s behind the clock mid-motion catches up; it skips only at rest.

    On a loaded machine the simulator process itself stalls (the bench saw 1.6 s): skipping
    that span while the trajectory moves froze the robot mid-motion and put the winches 1.5 s
    further along the ellipse: every cable went slack. Stepped instead, the stalled drive
    ends exactly as one that never stalled. A span where the trajectory in force is at rest
    is still skipped (exact: nothing moves; a clock jump of hours is not simulated).
    """
    robot, plan = lab
    p0 = plan.segments[0].center0
    values = plan_points(robot, plan, message_times(0.0, plan.end_time, 1000.0, 1.0, None))
    lag_ns, max_lag_ns = round(1.5 * NS), NS
    stall_at = ORIGIN + round(plan.segments[1].t_end * NS)  # full speed, outside the workspace
    drives = {}
    for label in ('steady', 'stalled'):
        drive = drive_at(robot, p0)
        follower = Follower(drive.rest.rho, drive.rest.tau, ORIGIN, 1e-4)
        assert follower.offer(points(values, ORIGIN), ORIGIN) is None
        clock, skipped, stall = ORIGIN, 0, label == 'stalled'
        end = ORIGIN + round((plan.end_time + 1.0) * NS)
        while clock < end:
            clock += PERIOD
            if stall and clock >= stall_at:
                clock, stall = clock + lag_ns, False  # the process ran nothing for 1.5 s
            skipped += drive.follow(follower, clock, 100, max_lag_ns)[1]
        drives[label] = (drive, skipped)
    (steady, _), (stalled, skipped) = drives['steady'], drives['stalled']
    a, b = steady.sim.stats, stalled.sim.stats
    print(f'\nstalled 1.5 s mid-motion: {b.slack_event_count} slack events, tensions '
          f'{min(b.min_tension):.3f}-{max(b.max_tension):.3f} N, skipped {skipped / NS:.3f} s, '
          f'largest lag {stalled.max_lag_ns / NS:.3f} s')
    assert b.slack_event_count == 0 and skipped == 0
    assert stalled.max_lag_ns >= lag_ns
    assert np.allclose(stalled.sim.position, steady.sim.position, atol=1e-9)
    assert np.allclose(b.min_tension, a.min_tension, rtol=1e-9)
    # At rest, a lag past max_lag is skipped: nothing to simulate.
    rest = stalled.sim_time_ns
    follower = Follower(stalled.rest.rho, stalled.rest.tau, ORIGIN, 1e-4)
    assert follower.offer(points(values, ORIGIN), ORIGIN) is None
    steps, skipped = stalled.follow(follower, rest + 3 * NS, 100, max_lag_ns)
    assert skipped == 3 * NS - PERIOD and steps == 1
