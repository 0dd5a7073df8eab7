"""The drive's joint_states tell a running generator what the drive follows (fake clock)."""

import math

from cspr_dynamic_traj import follow_watch as fw
from cspr_dynamic_traj.core.transitions import Options
from cspr_dynamic_traj.generator import Generator, request_from_values
from cspr_dynamic_traj.requests import robot_from_file
from cspr_dynamic_traj.stream import Stream
import numpy as np
import pytest

ELLIPSE = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
           'phase': [0.0, 1.5707963267948966, 0.6]}
RATE = 500.0
TRAJECTORY_RATE = 20.0
CHECK = 1.0 / TRAJECTORY_RATE


class Drive:
    """An Outbox and the drive behind it: it follows whatever of the stream reaches it."""

    def __init__(self) -> None:
        self.trajectories = []   # every trajectory sent
        self.received = []       # those that reached the drive
        self.lapses = []
        self.changes = 0
        self.link = True
        self.latest = None       # the newest joint state the generator has seen
        self.refuse = False      # the drive refuses every trajectory (a clock off)

    def allowed(self) -> bool:
        return True

    def setpoint(self, index, row) -> None:
        pass

    def trajectory(self, trajectory) -> bool:
        self.trajectories.append(trajectory)
        if self.link and not self.refuse and self.continues(trajectory):
            self.received.append(trajectory)
        return True

    def continues(self, trajectory) -> bool:
        """Whether a trajectory continues the one in force where it takes over (the join)."""
        if not self.received:
            return True
        t = np.array([trajectory.built_at])
        old = self.received[-1].tail.plan.sample(t).rho
        return np.max(np.abs(trajectory.tail.plan.sample(t).rho - old)) <= 1e-4

    def lapsed(self, lapse) -> None:
        self.lapses.append(lapse)

    def trajectory_failed(self, reason) -> None:
        raise AssertionError(reason)

    def measurement(self):
        return self.latest

    def follow_changed(self) -> None:
        self.changes += 1

    def lengths(self, t: float, rest: np.ndarray) -> np.ndarray:
        """Return the cable lengths at t: on the last trajectory received (its tail after)."""
        if not self.received:
            return rest
        return self.received[-1].tail.plan.sample(np.array([t])).rho[0]

    def measure(self, t: float, rest: np.ndarray, noise: float = 0.0) -> None:
        """Measure at time t; the generator sees it at once (if the link is up)."""
        if self.link:
            rho = self.lengths(t, rest) + noise
            self.latest = fw.Measurement(t, rho, t)


@pytest.fixture
def rig():
    """Return a generator on the lab ellipse (2.0 rad/s), its stream with a watch, a drive."""
    robot = robot_from_file('config/lab_robot.yaml')
    gen = Generator(robot, Options(), ELLIPSE['center'], lead=0.1)
    assert gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.0}), 0.0).success
    stream = Stream(gen, RATE, 10, 0.5, TRAJECTORY_RATE)
    stream.follow = fw.FollowWatch()
    rest = gen.plan.sample(np.array([0.0])).rho[0]
    return gen, stream, Drive(), rest


def run(rig, t0: float, t1: float, measure: bool = True) -> None:
    """Send a trajectory every period from t0 to t1, the drive measuring at each."""
    gen, stream, drive, rest = rig
    for t in np.arange(t0, t1, CHECK):
        if measure:
            drive.measure(t - 0.002, rest)  # measured a little before it is read
        stream.send_trajectory(t, drive)


def hold_start(gen) -> float:
    return gen.plan.segments[-1].t_start


def test_a_drive_that_follows_changes_nothing(rig):
    """Measurements on the plan (a millimetre off, as a lagging drive): following."""
    gen, stream, drive, rest = rig
    plan = gen.plan
    for t in np.arange(0.0, hold_start(gen) + 3.0, CHECK):
        drive.measure(t, rest, noise=1e-3)
        stream.send_trajectory(t, drive)
    assert gen.plan is plan and not drive.lapses
    assert stream.follow.state == fw.FOLLOWING and drive.changes == 1


@pytest.mark.parametrize('outage, at_rest', [(2.0, False), (4.0, True)])
def test_a_cut_link_adopts_the_tail_the_drive_is_on(rig, outage, at_rest):
    """Cut mid-ellipse: silent, then on the drive's tail (still running, or ended)."""
    gen, stream, drive, rest = rig
    cut = hold_start(gen) + 2.0
    run(rig, 0.0, cut)
    drive.link = False
    run(rig, cut, cut + outage)
    assert stream.follow.state == fw.SILENT_STATE and 'no joint_states for' in \
        stream.follow.detail
    assert not drive.lapses and gen.phase(cut + outage) == 'PERIODIC'
    drive.link = True
    last = drive.received[-1]
    run(rig, cut + outage, cut + outage + 0.5)
    assert len(drive.lapses) == 1
    lapse = drive.lapses[0]
    found = lapse.found
    print(f'\nlink down {outage} s: adopted at t = {lapse.detected_at - cut - outage:.3f} s '
          f'after the link came back; tail sent at {lapse.sent_at - cut:.3f} s after the cut '
          f'(the drive got the last at {last.built_at - cut:.3f} s), at rest {found.at_rest}, '
          f'{found.matches} matching, {found.off_plan:.3f} m off the plan')
    assert lapse.detected_by == 'joint_states' and found.at_rest == at_rest
    assert lapse.detected_at - (cut + outage) <= 4 * CHECK
    # The plan is now what the drive does, from the detection on: exactly its tail's path.
    later = np.linspace(lapse.detected_at, lapse.detected_at + 4.0, 200)
    np.testing.assert_allclose(gen.plan.sample(later).rho, last.tail.plan.sample(later).rho,
                               atol=1e-9)
    # the last sent before the last joint state seen (checked once a trajectory period): the
    # one the drive got last, or one sent a period before it
    assert last.built_at - 2 * CHECK - 1e-9 <= lapse.sent_at <= last.built_at
    assert gen.phase(lapse.detected_at) == ('REST' if at_rest else 'RAMP_DOWN')
    # The next trajectories continue what the drive holds: it accepts them; nothing moves.
    run(rig, cut + outage + 0.5, cut + outage + 4.0)
    assert len(drive.lapses) == 1 and stream.follow.state == fw.FOLLOWING
    end = gen.plan.sample(np.array([cut + outage + 4.0]))
    np.testing.assert_allclose(end.p[0], ELLIPSE['center'], atol=1e-9)
    assert gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.2}),
                      cut + outage + 4.0).success


def test_a_drive_that_refuses_everything_leaves_the_generator_at_rest(rig):
    """A start the drive never got (its clock check refused it): the plan rests again."""
    robot = robot_from_file('config/lab_robot.yaml')
    gen = Generator(robot, Options(), ELLIPSE['center'], lead=0.1)
    stream = Stream(gen, RATE, 10, 0.5, TRAJECTORY_RATE)
    stream.follow = fw.FollowWatch()
    drive = Drive()
    rest = gen.plan.sample(np.array([0.0])).rho[0]
    run((gen, stream, drive, rest), 0.0, 1.0)
    drive.refuse = True
    assert gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.0}), 1.0).success
    ramp = gen.plan.segments[1].t_start
    run((gen, stream, drive, rest), 1.0, 4.0)
    assert len(drive.lapses) == 1
    lapse = drive.lapses[0]
    print(f'\nrefused start: the plan rests again from t = {lapse.detected_at:.3f} s (the '
          f'ramp-up began at {ramp:.3f} s), {lapse.found.off_plan * 1e3:.1f} mm off the plan')
    assert lapse.found.at_rest and lapse.sent_at < 1.0 and lapse.found.off_plan > fw.OFF_PLAN
    assert gen.phase(4.0) == 'REST' and len(gen.plan.segments) == 1
    assert lapse.detected_at < ramp + 0.6  # the ramp-up leaves the rest by 3 cm quickly


def test_one_glitch_and_a_stalled_generator_are_no_verdict(rig):
    """One far measurement changes nothing; after a 1 s stall of its own, no silence at once."""
    gen, stream, drive, rest = rig
    t0 = hold_start(gen) + 1.0
    run(rig, 0.0, t0)
    plan = gen.plan
    drive.latest = fw.Measurement(t0, drive.lengths(t0, rest) + 0.2, t0)
    stream.send_trajectory(t0 + 0.01, drive)
    run(rig, t0 + CHECK, t0 + 1.0)
    assert gen.plan is plan and not drive.lapses and stream.follow.state == fw.FOLLOWING
    # A stall of 1 s: the measurements of that second are not read yet at the first look.
    watch = fw.FollowWatch()
    seen = fw.Measurement(t0 + 0.9, drive.lengths(t0 + 0.9, rest), t0 + 0.92)
    watch.observe(gen.plan, seen, t0 + 0.92)
    assert watch.state == fw.FOLLOWING
    watch.observe(gen.plan, seen, t0 + 1.92)
    assert watch.state == fw.FOLLOWING
    watch.observe(gen.plan, seen, t0 + 1.97)
    assert watch.state == fw.SILENT_STATE


def test_off_every_tail_is_reported_and_searched_sparingly(rig, monkeypatch):
    """A robot somewhere no tail sent goes: 'off plan', nothing adopted, one search a 0.5 s."""
    gen, stream, drive, rest = rig
    t0 = hold_start(gen) + 1.0
    run(rig, 0.0, t0)
    plan = gen.plan
    searches = []
    real = stream.follow._search
    monkeypatch.setattr(stream.follow, '_search', lambda now: searches.append(1) or real(now))
    for t in np.arange(t0, t0 + 2.0, CHECK):
        drive.latest = fw.Measurement(t, rest + 0.3, t)
        stream.send_trajectory(t, drive)
    assert gen.plan is plan and not drive.lapses
    assert stream.follow.state == fw.OFF_PLAN_STATE and 'on no stop tail sent' in \
        stream.follow.detail
    assert 3 <= len(searches) <= 5, searches


def test_records_one_per_distinct_tail_and_old_ones_merge_per_rest_point(rig):
    """A hold's trajectories share a tail per stop phase; old records keep one per rest point."""
    gen, stream, drive, rest = rig
    t0 = hold_start(gen) + 1.0
    run(rig, 0.0, t0 + 3.0, measure=False)
    watch = stream.follow
    in_hold = [r for r in watch.records if r.first_built >= t0]
    period = 2.0 * math.pi / 2.0
    # about one per stop phase (36 a period; each trajectory's horizon ends 50 ms later)
    assert 3.0 / (period / 36) - 3 <= len(in_hold) <= 3.0 / (period / 36) + 3
    assert all(r.last_built >= r.first_built for r in watch.records)
    before = len(watch.records)
    watch._prune(t0 + 3.0 + fw.KEEP + 10.0)
    centre = [r for r in watch.records if np.allclose(r.rest_rho, in_hold[-1].rest_rho)]
    print(f'\nrecords: {before} for {t0 + 3.0:.1f} s, {len(in_hold)} in 3 s of the hold; '
          f'{len(watch.records)} after merging the old ones')
    assert len(centre) == 1 and centre[0] is watch.records[-1]


def test_a_drive_clock_ahead_leaves_the_generator_at_rest_at_once():
    """Stamps 2 s ahead of the plan: the plan's rest is taken, not a tail that ends later."""
    robot = robot_from_file('config/lab_robot.yaml')
    gen = Generator(robot, Options(), ELLIPSE['center'], lead=0.1)
    stream = Stream(gen, RATE, 10, 0.5, TRAJECTORY_RATE)
    stream.follow = fw.FollowWatch()
    drive = Drive()
    drive.refuse = True
    rest = gen.plan.sample(np.array([0.0])).rho[0]
    run((gen, stream, drive, rest), 0.0, 1.0)
    assert gen.handle('start', request_from_values({**ELLIPSE, 'omega': 2.0}), 1.0).success
    ramp = gen.plan.segments[1].t_start
    for t in np.arange(1.0, 4.0, CHECK):
        drive.latest = fw.Measurement(t + 2.0, rest, t)  # its clock 2 s ahead of ours
        stream.send_trajectory(t, drive)
        if drive.lapses:
            break
    assert len(drive.lapses) == 1
    lapse = drive.lapses[0]
    print(f'\ndrive clock 2 s ahead: adopted at t = {lapse.detected_at:.3f} s (the ramp-up '
          f'from {ramp:.3f} s), a tail at rest from {lapse.rest_at:.3f} s '
          f'({lapse.found.matches} matching)')
    assert lapse.rest_at <= lapse.detected_at and gen.phase(lapse.detected_at) == 'REST'
    assert len(gen.plan.segments) == 1  # the rest sent before the start
