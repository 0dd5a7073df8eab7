"""
The network failing between the hosts (issue 13): links cut mid-motion, a host gone.

Lab robot, lab ellipse outside the static workspace (omega 2.0 rad/s), the winch simulator
on the wall clock following ``cable_trajectory`` (the fail-safe stream of issue 10: each
message holds 0.5 s of the plan and then a stop tail), every process on its test host
(test/linkfaults.py). Each test prints its figures (slack events, tracking error, where the
robot ended, time to detect, messages lost, the load) before it asserts.
"""

import math
import time

from linkfaults import FaultFigures, JOINTS, kinds, LAB, missing_between, NS, OMEGA, \
    PERIOD_NS, Rig, SETPOINTS, TRAJECTORY
from nethosts import diag, hosts_or_skip
import pytest
import yaml

pytestmark = pytest.mark.slow
# After a link comes back, DDS has to match again once the 1 s lease dropped the peers
# (announcements every 0.25 s): messages published before that cannot reach the reader.
REMATCH_S = 2.0
TRACKING_M = 1e-3  # the drive follows the trajectory in force within 1 mm (issue 10)


@pytest.fixture
def rig(tmp_path):
    """Yield the system on three fresh test hosts; stop and remove everything afterwards."""
    with hosts_or_skip() as hosts:
        made = Rig(hosts, tmp_path)
        try:
            yield made
        finally:
            made.stop()


def _periodic(rig: Rig) -> int:
    """Start the lab ellipse; return once one period of periodic motion ran [ns]."""
    _, ramped = rig.request('start', omega=OMEGA, **LAB)
    periodic = ramped + int(2 * math.pi / OMEGA * NS)
    rig.wait_until(periodic)
    return periodic


def _tripped(d: dict) -> bool:
    return d['values'].get('watchdog') == 'tripped'


def _detection(rig: Rig, down: int, up: int) -> dict:
    """Who noticed a planner-drive fault, and how long after the cut (or the link's return)."""
    back = [e['arrival'] for e in rig.drive.of('tr') if e['arrival'] > up]
    return {'simulator watchdog': rig.first_report(rig.drive, 'winch_simulator', _tripped,
                                                   down),
            'generator WARN': rig.first_report(rig.planner, 'trajectory_generator',
                                               lambda d: d['level'] >= 1, down),
            'trajectories at the drive again after the link came back':
                (back[0] - up) / NS if back else None}


def _generator_after(rig: Rig, since_ns: int) -> dict:
    """Return the generator's last diagnostic stamped after ``since_ns`` (seen in planner)."""
    found = diag(rig.planner, 'trajectory_generator', since_ns=since_ns)
    assert found, 'no generator diagnostics after the fault'
    return found[-1]


def _sim_text(values: dict) -> str:
    """Return the simulator's command figures: accepted, refused by kind, latency."""
    return (f"drive: commands accepted {values.get('commands accepted')}, refused "
            f"{values.get('bad commands by kind')}, stamp-to-receipt latency p50/p99 "
            f"{values.get('latency_p50_ms')}/{values.get('latency_p99_ms')} ms")


def test_planner_drive_down_300ms_mid_ellipse(rig):
    """0.3 s outage mid-ellipse: 0 slack events, the motion goes on along the plan."""
    _periodic(rig)
    slack0, sim0 = rig.slack_count(), rig.simulator_values()
    down, up = rig.cut('planner', 'drive', 0.3)
    rig.wait_until(up + 5 * NS)
    generator = _generator_after(rig, up + 2 * NS)
    detect = _detection(rig, down, up)
    sim = rig.simulator_values()
    lost = rig.trajectories_lost(down, up, up + 3 * NS)
    lost[f'{JOINTS} towards planner'] = rig.joints_lost_towards(rig.planner, down, up)
    figures = rig.figures('planner-drive down 0.3 s mid-ellipse', down, lost, detect, slack0)
    values = generator['values']
    print(f'\n{figures.text()}; {_sim_text(sim)}; generator after: phase '
          f"{values.get('phase')}, lapses {values.get('stream_lapses')}, drive "
          f"{values.get('follow_state')}")
    assert figures.slack_events == 0
    assert figures.tracking_error_m <= TRACKING_M
    # Still on the ellipse, along the plan: moving, no lapse, the drive's joint_states on
    # the plan, and the drive took the generator's trajectories again (no jump refused).
    assert values.get('phase') == 'PERIODIC' and values.get('stream_lapses') == '0'
    assert values.get('follow_state') == 'following' and figures.end_speed_m_s > 0.5
    jumps = kinds(sim['bad commands by kind']).get('jump', 0)
    assert jumps == kinds(sim0['bad commands by kind']).get('jump', 0)
    assert int(sim['commands accepted']) > int(sim0['commands accepted']) + 4 * 20


def _lapse_seen(rig: Rig, since_ns: int) -> dict:
    """Return the generator's status once it adopted a tail from joint_states, or {}."""
    for event in reversed(rig.planner.of('status')):
        if event['arrival'] < since_ns:
            break
        status = yaml.safe_load(event['data'])
        lapse = status['stream'].get('last_lapse') or {}
        if status['stream']['lapsed'] and lapse.get('detected_by') == 'joint_states':
            return dict(status, arrival=event['arrival'])
    return {}


def _outage_3s(rig: Rig, start_ns: int, fault: str) -> FaultFigures:
    """Cut planner-drive for 3 s at ``start_ns``; measure; check rest, report, a new start."""
    rig.wait_until(start_ns)
    slack0 = rig.slack_count()
    down, up = rig.cut('planner', 'drive', 3.0)
    at_up = rig.end_state()  # the robot as the drive saw it while the link was down
    rig.planner.wait_for(lambda: _lapse_seen(rig, down), 20, 'the generator learning that '
                         'the robot is on a stop tail')
    status = _lapse_seen(rig, down)
    lapse = status['stream']['last_lapse']
    rest_ns = status['origin_stamp_ns'] + int(lapse['rest_at'] * NS)
    rig.wait_until(max(rest_ns, status['arrival']) + NS)
    sim_then = rig.simulator_values()
    rig.wait_until(time.time_ns() + NS)  # a second more: the drive takes what is sent
    generator = _generator_after(rig, max(rest_ns, status['arrival']) + NS // 2)
    detect = _detection(rig, down, up)
    detect['generator adopted the tail, after the link came back'] = \
        (status['arrival'] - up) / NS
    sim = rig.simulator_values()
    lost = rig.trajectories_lost(down, up, up + REMATCH_S * NS)
    lost[f'{JOINTS} towards planner'] = rig.joints_lost_towards(rig.planner, down, up)
    figures = rig.figures(fault, down, lost, detect, slack0)
    values = generator['values']
    print(f'\n{figures.text()}; when the link came back: {1e3 * at_up[2]:.1f} mm/s, '
          f'{at_up[1]:.3f} m from the centre; {_sim_text(sim)}; generator then: '
          f"{generator['message']!r}, phase {values.get('phase')}, drive "
          f"{values.get('follow_state')}; the tail ended at rest "
          f'{(rest_ns - down) / NS:.3f} s after the cut')
    assert figures.slack_events == 0
    assert figures.tracking_error_m <= TRACKING_M  # along the trajectory in force: the tail
    assert figures.end_speed_m_s < 1e-3 and figures.end_from_center_m < 0.01  # at rest there
    # The generator knows: its plan is the drive's tail, at rest now, and it says so.
    assert values.get('phase') == 'REST' and values.get('stream_lapsed') == 'True'
    assert generator['level'] == 1 and 'the stream lapsed at the drive' in generator['message']
    assert values.get('follow_state') == 'following'
    # The drive takes its trajectories again: they continue what it does.
    assert kinds(sim['bad commands by kind']).get('jump', 0) == \
        kinds(sim_then['bad commands by kind']).get('jump', 0)
    assert int(sim['commands accepted']) > int(sim_then['commands accepted']) + 10
    # The operator starts again: accepted, and the drive follows it.
    started, ramped = rig.request('start', omega=OMEGA, **LAB)
    rig.wait_until(ramped + NS)
    moved = rig.end_state()
    print(f'a new start: followed, {1e3 * moved[2]:.0f} mm/s over the last second, tracking '
          f'{1e3 * rig.tracking(started):.3f} mm, slack events {rig.slack_count() - slack0}')
    assert moved[2] > 0.5 and rig.tracking(started) <= TRACKING_M
    assert rig.slack_count() == slack0
    return figures


def test_planner_drive_down_3s_mid_ellipse(rig):
    """3 s outage mid-ellipse: 0 slack, rest on the stop tail, reported, a new start works."""
    _outage_3s(rig, _periodic(rig), 'planner-drive down 3 s mid-ellipse')


def test_planner_drive_down_3s_mid_frequency_change(rig):
    """The same with the outage starting in the middle of a frequency change (2.0 -> 2.6)."""
    _periodic(rig)
    middle = rig.segment_middle_ns('change_frequency', omega=2.6)
    _outage_3s(rig, middle, 'planner-drive down 3 s mid-frequency-change')


def test_drive_logger_down_2s(rig):
    """
    2 s outage between drive and logger: the gap is reported, nothing outside it is lost.

    The recorder says so on /diagnostics (WARN while joint_states is silent), in its log and
    in the bag (``/run_recorder/gaps``); the bag holds every joint state the drive published
    outside the outage (and the DDS re-match after it), and every trajectory and setpoint
    (planner-logger link, untouched). The robot does not notice: this link carries nothing
    it needs.
    """
    _periodic(rig)
    slack0 = rig.slack_count()
    down, up = rig.cut('drive', 'logger', 2.0)
    rig.wait_until(up + 4 * NS)
    # WARN while silent; its message names the first silent topic, 'silent now' all of them
    warned = rig.first_report(rig.logger, 'run_recorder', lambda d: d['level'] == 1 and
                              JOINTS in d['values'].get('silent now', ''), down)
    rig.stop()
    joints = rig.bag_stamps(JOINTS)
    setpoints = rig.bag_stamps(SETPOINTS)
    window = (down - NS // 2, up + int(REMATCH_S * NS))
    after = [s for s in joints if s > up - NS // 5]
    rematch_s = (after[0] - up) / NS if after else math.nan
    drive_missing = {(g['last'], g['next']) for g in rig.drive.of('js_gap')}
    outside = [(a, b) for a, b in _steps(joints) if (b < window[0] or a > window[1]) and
               (a, b) not in drive_missing]
    inside = missing_between(joints, window[0], window[1])
    with_gaps = [yaml.safe_load(m) for m in _gap_texts(rig)]
    log = rig.recorder.log_text()
    trajectories = rig.bag_stamps(TRAJECTORY)
    at_drive = sorted(e['stamp'] for e in rig.drive.of('tr'))
    lost = {JOINTS + ' inside': inside,
            JOINTS + ' outside': sum(round((b - a) / PERIOD_NS) - 1 for a, b in outside),
            SETPOINTS: missing_between(setpoints, window[0], window[1]) -
            _drive_skipped(rig, window),
            TRAJECTORY + ' (in the bag, of those the drive got)': sum(
                s not in set(trajectories) for s in at_drive if window[0] <= s <= window[1])}
    figures = rig.figures('drive-logger down 2 s', down, lost,
                          {'recorder WARN on /diagnostics': warned}, slack0)
    print(f'\n{figures.text()}; joint states back in the bag {rematch_s:.3f} s (stamp scale) '
          f'after the link came up; gaps in the bag: {with_gaps}')
    assert warned is not None and warned < 2.0
    # One gap spans the outage; any other is a hole the drive saw too (the simulator skipped
    # ticks on this loaded machine); the last, open one is the simulator stopped first.
    joint_gaps = [g for g in with_gaps if g['topic'] == JOINTS and not g['open']]
    spanning = [g for g in joint_gaps if g['start_ns'] < up and g['end_ns'] > down]
    assert len(spanning) == 1 and 1.8 < spanning[0]['duration_s'] < 2.0 + REMATCH_S
    holes = [(a, b) for a, b in drive_missing]
    for gap in joint_gaps:
        if gap not in spanning:
            assert any(a <= gap['stamp_before'] < b or a < gap['stamp_after'] <= b
                       for a, b in holes), (gap, holes)
    assert f'gap on {JOINTS}' in log
    assert not outside, [((a - up) / NS, (b - a) / NS) for a, b in outside]
    assert inside > 0.8 * 2.0 * 500  # the outage really cut the stream
    assert lost[SETPOINTS] == 0 and lost[TRAJECTORY + ' (in the bag, of those the drive got)'] \
        == 0
    assert figures.slack_events == 0 and figures.tracking_error_m <= TRACKING_M


def _steps(stamps) -> list:
    """Return (last, next) of every step between stamps longer than 1.5 periods."""
    return [(a, b) for a, b in zip(stamps, stamps[1:]) if b - a > 1.5 * PERIOD_NS]


def _drive_skipped(rig: Rig, window) -> int:
    """Grid points the drive saw missing in the window too: the generator skipped them."""
    return sum(max(0, round((g['next'] - g['last']) / PERIOD_NS) - 1)
               for g in rig.drive.of('sp_gap') if window[0] <= g['last'] <= window[1])


def _gap_texts(rig: Rig) -> list:
    from cspr_dynamic_traj.bag.reader import deserialize, open_bag
    with open_bag(rig.bag) as bag:
        return [deserialize(m.type, m.data).data for m in bag.messages(['/run_recorder/gaps'])]


def test_planner_host_gone_for_good(rig):
    """Every planner process killed mid-ellipse: the watchdog reports it, the robot rests."""
    _periodic(rig)
    slack0 = rig.slack_count()
    killed = rig.kill_host('planner')
    rig.wait_until(killed + 8 * NS)
    last = max((e['arrival'] for e in rig.drive.of('tr')), default=None)

    def level(d: dict, level: int, message: str) -> bool:
        return d['level'] == level and d['message'] == message
    detect = {'simulator watchdog': rig.first_report(rig.drive, 'winch_simulator', _tripped,
                                                     killed),
              'drive ERROR trajectory stream lost': rig.first_report(
                  rig.drive, 'winch_simulator',
                  lambda d: level(d, 2, 'trajectory stream lost'), killed),
              'drive WARN at rest on the last point': rig.first_report(
                  rig.drive, 'winch_simulator', lambda d: level(
                      d, 1, 'trajectory stream lost; at rest on the last point'), killed)}
    sim = rig.simulator_values()
    lost = {f'{TRAJECTORY}: the last reached the drive, s before the kill':
            round((killed - last) / NS, 3) if last else None}
    figures = rig.figures('planner host gone', killed, lost, detect, slack0)
    print(f'\n{figures.text()}; {_sim_text(sim)}; drive now: {sim.get("state")!r}, follower '
          f'{sim.get("follower")!r}')
    assert detect['simulator watchdog'] is not None and detect['simulator watchdog'] < 1.0
    assert detect['drive WARN at rest on the last point'] is not None
    assert figures.slack_events == 0 and figures.tracking_error_m <= TRACKING_M
    assert figures.end_speed_m_s < 1e-3 and figures.end_from_center_m < 0.01
