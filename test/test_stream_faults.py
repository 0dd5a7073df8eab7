"""
Stream faults (issue 10 section 4): the generator paused or killed mid-ellipse, real processes.

The lab robot (config/lab_robot.yaml) on the lab ellipse at omega 2.0 rad/s, whose -x side
leaves the static workspace. The generator and the winch simulator run as a user starts them
(``cspr_dynamic_traj.processes``), on the wall clock, the simulator following
``cable_trajectory`` (the fail-safe path) at rest at the generator's ``rest_position``. This
process watches them over DDS (``FaultWatch``) and inflicts the faults: SIGSTOP / SIGCONT
right after a trajectory arrived (so the stall the stream sees is the pause plus the
delivery and wake-up delays, which are measured), SIGKILL. Every wait is a poll with a
deadline on the state it needs ("mid-ellipse": the generator says PERIODIC and the robot is
outside the static workspace). Every figure is printed (``pytest -s``) and the module ends
with the fault table of both paths (msg_docs/reliability.md quotes it). The same faults with
the drive on ``cable_setpoints`` are measured and printed only: that path is not stall-safe.

A pause is "shorter than the horizon" when the stamps of the last trajectory before it and the
first after it are less than the horizon apart. On a loaded machine the generator may wake
late enough after a 0.45 s pause that the stall outlasts the 0.5 s horizon: that attempt must
then show the lapse behaviour, is reported as a machine stall, and is tried again.
"""

import math
import os
import time
from typing import List, Optional

from conftest import new_domain_id
from cspr_dynamic_traj import fault_watch as fw
from cspr_dynamic_traj import processes
from cspr_dynamic_traj.fault_watch import FaultWatch, NS, Outcome, outcome_table, Pause
from cspr_dynamic_traj.fault_watch import REST_SPEED
from cspr_dynamic_traj.requests import config_dir, robot_from_file
import numpy as np
import pytest

ROBOT_FILE = os.path.join(config_dir(), 'lab_robot.yaml')
ROBOT = robot_from_file(ROBOT_FILE)
CENTER = (0.0, 0.0, 1.5)
LAB = {'center': list(CENTER), 'amplitude': [1.1, 0.9, 0.25],
       'phase': [0.0, math.pi / 2, 0.6], 'omega': 2.0}
CHANGED_OMEGA = 2.5  # inside the lab ellipse's range [1.53, 2.99] rad/s
GENERATOR_ARGS = ('-p', 'rest_position:=[0.0, 0.0, 1.5]')
SIMULATOR_ARGS = ('-p', 'initial_position:=[0.0, 0.0, 1.5]')
TRAJECTORY, SETPOINTS = 'cable_trajectory', 'cable_setpoints'
HORIZON_NS = NS // 2  # the generator's default horizon
GRID_NS = 2_000_000  # the lab robot's 500 Hz control grid: stamps are on it
TRACKING_LIMIT = 1e-3  # m
CENTER_LIMIT = 1e-3  # m: "at rest at the centre"
STARTUP_S = 90.0
OBSERVE_S = 2.0  # after SIGCONT
ATTEMPTS = 3  # for a 0.45 s pause the machine may stretch past the horizon


class Rig:
    """Generator and simulator processes on a domain of their own, and this process's watch."""

    def __init__(self, log_dir, path: str = TRAJECTORY) -> None:
        self.path = path
        self.domain = new_domain_id()
        self.env = processes.environment(self.domain)
        self.procs = processes.Processes(str(log_dir))
        self.running = ['simulator', 'generator']
        self.watch: Optional[FaultWatch] = None
        try:
            self.sim = self.procs.start('simulator', processes.node_command(
                'winch_simulator', ROBOT_FILE, *SIMULATOR_ARGS, '-p', f'command_topic:={path}'),
                self.env)
            self.gen = self.start_generator()
            self.watch = FaultWatch(self.domain, ROBOT)
            self.ready()
        except BaseException:
            self.close()
            raise

    def start_generator(self) -> processes.Process:
        """Start (or restart) the generator resting at the centre."""
        gen = self.procs.start('generator', processes.node_command(
            'trajectory_generator', ROBOT_FILE, *GENERATOR_ARGS), self.env)
        if 'generator' not in self.running:
            self.running.append('generator')
        return gen

    def check(self) -> None:
        """Raise if a process that should run has exited."""
        self.procs.check_alive(*self.running)

    def ready(self, since_ns: int = 0) -> float:
        """Wait until the generator's services are up and a status since says 'known'."""
        watch = self.watch

        def known() -> bool:
            fresh = watch.statuses and watch.statuses[-1][0] > since_ns
            return bool(fresh) and watch.status.get('robot_state') == 'known' and \
                watch.client.wait_ready(0.05)[0]
        return watch.until(known, STARTUP_S, 'generator ready (services up, robot state '
                           'known)', self.check)

    def request(self, kind: str, **values) -> str:
        """Make a request; assert it is accepted; return the verdict's first line."""
        ok, message = self.watch.client.request(kind, 60.0, **values)
        assert ok, message
        return message.splitlines()[0]

    def mid_ellipse(self) -> float:
        """Wait until the generator holds PERIODIC and the robot is outside the workspace."""
        return self.watch.until(self.watch.mid_ellipse, 60.0, 'robot mid-ellipse (PERIODIC, '
                                'outside the static workspace)', self.check)

    def pause(self, seconds: float) -> Pause:
        """SIGSTOP the generator right after a trajectory, SIGCONT it ``seconds`` later."""
        return fw.pause(self.watch, self.gen, seconds, self.check,
                        lambda: self.procs.check_alive('simulator'))

    def kill(self) -> tuple:
        """SIGKILL the generator right after a trajectory; return (kill time, that trajectory)."""
        killed = fw.kill(self.watch, self.gen, self.check)
        self.running.remove('generator')
        return killed

    def rest_on_tail(self, after_ns: int, tail_end_ns: int) -> int:
        """Wait until the tail's end + 1 s has passed with the robot at rest; return since."""
        since = fw.rest_on_tail(self.watch, after_ns, tail_end_ns, self.check)
        assert since is not None and since <= tail_end_ns + NS, (
            f'the robot was not at rest within the tail and 1 s: at rest from '
            f'{None if since is None else (since - tail_end_ns) / NS} s after the tail end')
        return since

    def outcome(self, fault: str, t_ns: int, slack0: int, note: str = '') -> Outcome:
        """Return the table row of a fault that began at t_ns."""
        return fw.outcome(self.watch, fault, self.path, t_ns, slack0, CENTER, note)

    def close(self) -> None:
        """Stop every process, leave the domain."""
        try:
            self.procs.stop()
        finally:
            if self.watch is not None:
                self.watch.close()


@pytest.fixture(scope='module')
def table():
    """Collect the fault table's rows; print it, both paths, at the end of the module."""
    rows: List[Outcome] = []
    yield rows
    if rows:
        order = {name: k for k, name in enumerate(dict.fromkeys(r.fault for r in rows))}
        rows.sort(key=lambda r: (order[r.fault], r.path != TRAJECTORY))
        print('\n\nstream faults (issue 10), lab ellipse at omega 2.0 rad/s:\n' +
              outcome_table(rows))


def _say(row: Outcome, extra: str = '') -> None:
    print(f'\n{row.fault} [{row.path}]: {row.slack} slack events, tracking error '
          f'{1e3 * row.tracking_m:.4f} mm, drive watchdog '
          f'{"-" if row.detect_s is None else f"{row.detect_s:.3f} s"} after the fault; '
          f'{row.ended}; {row.note}{extra}')


def _short_pause(rig: Rig, seconds: float) -> tuple:
    """Pause once mid-ellipse; assert what the stall the stream saw calls for; (short, row)."""
    watch = rig.watch
    rig.mid_ellipse()
    pause = rig.pause(seconds)
    watch.for_seconds(OBSERVE_S, rig.check)
    end_ns = pause.cont_ns + int(OBSERVE_S * NS)
    lapses = int(watch.stream().get('lapses', 0)) - pause.lapses0
    deviation = watch.plan_deviation(pause.segments, pause.origin_ns, pause.stop_ns, end_ns)
    _, speeds = watch.speeds(pause.cont_ns, end_ns)
    row = rig.outcome(f'SIGSTOP {seconds:g} s mid-ellipse', pause.stop_ns, pause.slack0,
                      f'stall seen {pause.gap_ns / NS:.3f} s')
    delivered_ms = (pause.stop_ns - pause.last.stamp_ns) / 1e6
    _say(row, f'; off the plan of before by {1e3 * deviation:.4f} mm; {lapses} lapse(s); '
         f'phase {watch.phase()}; SIGSTOP {delivered_ms:.1f} ms after the last trajectory stamp'
         f'; first after SIGCONT stamped '
         f'{(pause.first.stamp_ns - pause.cont_ns) / 1e6:.1f} ms after it')
    assert row.slack == 0
    assert row.tracking_m <= TRACKING_LIMIT
    short = pause.gap_ns < HORIZON_NS - GRID_NS
    if short:
        assert lapses == 0 and watch.phase() == 'PERIODIC', watch.stream()
        assert deviation <= TRACKING_LIMIT
        assert speeds.size and float(np.min(speeds)) > 0.5, 'the motion did not go on'
    elif pause.gap_ns > HORIZON_NS + GRID_NS:
        assert lapses == 1, watch.stream()
    return short, row


def test_pauses_shorter_than_the_horizon_change_nothing_the_robot_follows(tmp_path, table):
    """SIGSTOP 0.2 s and 0.45 s mid-ellipse: no slack, <= 1 mm, the ellipse goes on."""
    rig = Rig(tmp_path)
    try:
        print('\nstart: ' + rig.request('start', **LAB))
        for seconds in (0.2, 0.45):
            for attempt in range(1, ATTEMPTS + 1):
                short, row = _short_pause(rig, seconds)
                table.append(row)
                if short:
                    break
                print(f'attempt {attempt}: the machine stretched the {seconds:g} s pause past '
                      'the horizon (a machine stall, not this fault); again')
                rig.watch.until(lambda: rig.watch.phase() == 'REST', 30.0, 'rest', rig.check)
                print('start: ' + rig.request('start', **LAB))
            else:
                pytest.fail(f'in {ATTEMPTS} attempts the stall of a {seconds:g} s pause always '
                            'outlasted the horizon')
    finally:
        rig.close()


def _long_pause(rig: Rig, seconds: float) -> Outcome:
    """Pause mid-ellipse for longer than the horizon; assert the stop on the tail and after."""
    watch = rig.watch
    rig.mid_ellipse()
    pause = rig.pause(seconds)
    tail_s = (pause.last.end_ns - pause.last.stamp_ns) / NS - HORIZON_NS / NS
    since = rig.rest_on_tail(pause.stop_ns, pause.last.end_ns)
    watch.until(lambda: int(watch.stream().get('lapses', 0)) == pause.lapses0 + 1, 10.0,
                'the lapse in the status', rig.check)
    stream = watch.stream()
    lapse = stream['last_lapse']
    assert stream['lapsed'] is True and 'the stream lapsed' in lapse['message']
    watch.until(lambda: any(d.values.get('stream_lapsed') == 'True' and d.level == 1
                            for d in watch.gen[-3:]), 5.0, 'a WARN stream_lapsed', rig.check)
    assert 'the stream lapsed' in rig.gen.log_text()
    watch.until(lambda: watch.phase() == 'REST', 10.0, 'phase REST', rig.check)
    # Nothing moves by itself: at rest, every trajectory since is one rest.
    rested = time.time_ns()
    watch.for_seconds(OBSERVE_S, rig.check)
    _, speeds = watch.speeds(rested)
    later = [t for t in watch.trajectories if t.received_ns > rested]
    off = float(np.linalg.norm(watch.position() - np.array(CENTER)))
    row = rig.outcome(f'SIGSTOP {seconds:g} s mid-ellipse', pause.stop_ns, pause.slack0,
                      f'at rest {(since - pause.last.end_ns) / NS:+.3f} s after the tail end')
    _say(row, f'; tail {tail_s:.3f} s after the horizon; lapse reported '
         f'{(lapse["detected_stamp_ns"] - pause.cont_ns) / 1e6:.1f} ms after SIGCONT; '
         f'{len(later)} trajectories at rest since, max speed {float(np.max(speeds)):.2e} m/s')
    assert row.slack == 0 and row.tracking_m <= TRACKING_LIMIT
    assert off <= CENTER_LIMIT, off
    assert later and not any(t.moving for t in later)
    assert float(np.max(speeds)) < REST_SPEED and watch.phase() == 'REST'
    return row


@pytest.mark.slow
def test_pauses_longer_than_the_horizon_stop_the_robot_on_the_tail(tmp_path, table):
    """SIGSTOP 1 s and 5 s: rest at the centre on the tail, the lapse reported, start works."""
    rig = Rig(tmp_path)
    try:
        for seconds in (1.0, 5.0):
            print('\nstart: ' + rig.request('start', **LAB))
            table.append(_long_pause(rig, seconds))
        # A new start after the lapse works: the ellipse again, the lapse flag cleared.
        print('start: ' + rig.request('start', **LAB))
        rig.mid_ellipse()
        assert rig.watch.stream()['lapsed'] is False
    finally:
        rig.close()


def _kill(rig: Rig, fault: str, during: Optional[dict] = None) -> Outcome:
    """SIGKILL the generator (within ``during``); assert rest at the centre, a restart adopts."""
    watch = rig.watch
    slack0, origin = watch.slack_events(), watch.origin_ns()
    kill_ns, last = rig.kill()
    if during is not None:
        t_kill = (kill_ns - origin) / NS
        assert during['t_start'] <= t_kill < during['t_start'] + during['duration'], (
            f'killed at t = {t_kill:.3f} s, outside the {during["kind"]} at '
            f'[{during["t_start"]:.3f}, +{during["duration"]:.3f}] s')
    since = rig.rest_on_tail(kill_ns, last.end_ns)
    watch.until(lambda: watch.sim[-1].message.endswith('at rest on the last point'), 5.0,
                'the drive at rest on the last point', rig.check)
    off = float(np.linalg.norm(watch.position() - np.array(CENTER)))
    row = rig.outcome(fault, kill_ns, slack0,
                      f'at rest {(since - last.end_ns) / NS:+.3f} s after the tail end')
    restarted = time.time_ns()
    rig.gen = rig.start_generator()
    took = rig.ready(restarted)
    detail = watch.status['robot_state_detail']
    _say(row, f'; restarted generator ready in {took:.1f} s: {detail}')
    assert row.slack == 0 and row.tracking_m <= TRACKING_LIMIT
    assert off <= CENTER_LIMIT, off
    assert watch.statuses[-1][0] > restarted and watch.status['robot_state'] == 'known'
    assert watch.phase() == 'REST'
    return row


@pytest.mark.slow
def test_kills_mid_ellipse_and_mid_frequency_change_leave_the_robot_at_rest(tmp_path, table):
    """SIGKILL mid-ellipse and mid-frequency-change: rest at the centre; a restart adopts it."""
    rig = Rig(tmp_path)
    try:
        print('\nstart: ' + rig.request('start', **LAB))
        rig.mid_ellipse()
        table.append(_kill(rig, 'SIGKILL mid-ellipse'))
        print('start: ' + rig.request('start', **LAB))
        rig.mid_ellipse()
        print('change_frequency: ' + rig.request('change_frequency', omega=CHANGED_OMEGA))
        rig.watch.until(lambda: rig.watch.phase() == 'FREQUENCY_CHANGE', 10.0,
                        'phase FREQUENCY_CHANGE', rig.check)
        active = rig.watch.status['active']
        print(f'the change runs from t = {active["t_start"]:.3f} s for '
              f'{active["duration"]:.3f} s')
        table.append(_kill(rig, 'SIGKILL mid-frequency-change', active))
    finally:
        rig.close()


SETPOINT_FAULTS = ('SIGSTOP 0.2 s mid-ellipse', 'SIGSTOP 0.45 s mid-ellipse',
                   'SIGSTOP 1 s mid-ellipse', 'SIGSTOP 5 s mid-ellipse', 'SIGKILL mid-ellipse',
                   'SIGKILL mid-frequency-change')


@pytest.mark.slow
@pytest.mark.parametrize('fault', SETPOINT_FAULTS)
def test_the_same_faults_on_the_setpoint_path_are_measured(tmp_path, table, fault):
    """
    The drive on cable_setpoints (wall clock): the same fault, measured and printed only.

    That path holds the last setpoint when the stream stops, which outside the static
    workspace is not a safe state: the figures are the "before" of reliability.md. Asserted:
    only that the fault was inflicted where it should be.
    """
    rig = Rig(tmp_path, SETPOINTS)
    try:
        print('\nstart: ' + rig.request('start', **LAB))
        rig.mid_ellipse()
        watch = rig.watch
        slack0 = watch.slack_events()
        if fault.startswith('SIGKILL'):
            if 'frequency' in fault:
                print('change_frequency: ' + rig.request('change_frequency',
                                                         omega=CHANGED_OMEGA))
                watch.until(lambda: watch.phase() == 'FREQUENCY_CHANGE', 10.0,
                            'phase FREQUENCY_CHANGE', rig.check)
            t_ns, _ = rig.kill()
            watch.for_seconds(4.0, rig.check)
        else:
            seconds = float(fault.split()[1])
            t_ns = rig.pause(seconds).stop_ns
            watch.for_seconds(4.0, rig.check)
        row = rig.outcome(fault, t_ns, slack0)
        table.append(row)
        _say(row)
        assert watch.position() is not None and row.slack >= 0
    finally:
        rig.close()
