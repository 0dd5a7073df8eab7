"""
The network failing between the hosts (issue 13): links cut mid-motion, a host gone.

Lab robot, lab ellipse outside the static workspace (omega 2.0 rad/s), wall-clock simulator,
every process on its test host (test/linkfaults.py). Each test prints its figures (slack
events, tracking error, where the robot ended, time to detect, messages lost) before it
asserts. The planner-drive faults and the planner host gone assert what the fail-safe stream
of issue 10 (``cable_trajectory``, a stop tail) promises; until it lands they fail on today's
per-period setpoint stream and are marked xfail(strict): the lead removes the marks after the
merge.
"""

import math

from linkfaults import FaultFigures, JOINTS, LAB, missing_between, NS, OMEGA, PERIOD_NS, Rig, \
    SETPOINTS
from nethosts import diag, hosts_or_skip
import pytest
import yaml

pytestmark = pytest.mark.slow
NEEDS_STREAM = pytest.mark.xfail(strict=True, reason='needs cable_trajectory (issue 10)')
# After a link comes back, DDS has to match again once the 1 s lease dropped the peers
# (announcements every 0.25 s): messages published before that cannot reach the reader.
REMATCH_S = 2.0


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


def _drive_detection(rig: Rig, since_ns: int) -> dict:
    """Who noticed a planner-drive fault, and how long after ``since_ns``."""
    return {'simulator watchdog': rig.first_report(rig.drive, 'winch_simulator', _tripped,
                                                   since_ns),
            'generator lost subscriber': rig.first_report(
                rig.planner, 'trajectory_generator', lambda d: d['level'] >= 1, since_ns)}


def _generator_after(rig: Rig, since_ns: int) -> dict:
    """Return the generator's last diagnostic stamped after ``since_ns`` (seen in planner)."""
    found = diag(rig.planner, 'trajectory_generator', since_ns=since_ns)
    assert found, 'no generator diagnostics after the fault'
    return found[-1]


@NEEDS_STREAM
def test_planner_drive_down_300ms_mid_ellipse(rig):
    """0.3 s outage mid-ellipse: 0 slack events, the motion goes on along the plan."""
    _periodic(rig)
    slack0 = rig.slack_count()
    down, up = rig.cut('planner', 'drive', 0.3)
    rig.wait_until(up + 5 * NS)
    generator = _generator_after(rig, up + 2 * NS)
    detect = _drive_detection(rig, down)
    rig.stop()
    lost = rig.setpoints_lost(down, up, up + 5 * NS)
    figures = rig.figures('planner-drive down 0.3 s mid-ellipse', down, lost, detect, slack0)
    print(f'\n{figures.text()}; generator after: {generator["values"].get("phase")}')
    assert figures.slack_events == 0
    assert figures.tracking_error_m <= 1e-3
    # Still on the ellipse: moving, and the generator's plan is still the periodic motion.
    assert generator['values'].get('phase') == 'PERIODIC' and figures.end_speed_m_s > 0.5


def _outage_3s(rig: Rig, start_ns: int, fault: str) -> FaultFigures:
    """Cut planner-drive for 3 s at ``start_ns``; measure; check rest, report, a new start."""
    rig.wait_until(start_ns)
    slack0 = rig.slack_count()
    down, up = rig.cut('planner', 'drive', 3.0)
    at_up = rig.end_state()  # the robot as the drive saw it while the link was down
    rig.wait_until(up + 4 * NS)
    generator = _generator_after(rig, up + 2 * NS)
    detect = _drive_detection(rig, down)
    # The window ended 1 s ago: its chunks of the live bag are on disk (1 s flush).
    lost = rig.setpoints_lost(down, up, up + 3 * NS)
    figures = rig.figures(fault, down, lost, detect, slack0)
    values = generator['values']
    report = f'{generator["message"]} {values}'.lower()
    print(f'\n{figures.text()}; when the link came back: {1e3 * at_up[2]:.1f} mm/s, '
          f'{at_up[1]:.3f} m from the centre; generator then: {generator["message"]!r}, '
          f'phase {values.get("phase")}, robot_state {values.get("robot_state")}')
    assert figures.slack_events == 0
    assert at_up[2] < 1e-3 and figures.end_speed_m_s < 1e-3  # at rest, on the tail
    assert figures.end_from_center_m < 0.01  # the tail ends at rest at the centre
    # The generator knows: its plan is the stop, and it says why (the words are issue 10's).
    assert values.get('phase') in ('REST', 'RAMP_DOWN')
    assert any(word in report for word in ('laps', 'tail', 'stopped')), report
    rig.request('start', omega=OMEGA, **LAB)  # the operator starts again: accepted
    return figures


@NEEDS_STREAM
def test_planner_drive_down_3s_mid_ellipse(rig):
    """3 s outage mid-ellipse: 0 slack, rest on the stop tail, reported, a new start works."""
    _outage_3s(rig, _periodic(rig), 'planner-drive down 3 s mid-ellipse')


@NEEDS_STREAM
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
    outside the outage (and the DDS re-match after it), and every setpoint (planner-logger
    link, untouched).
    """
    _periodic(rig)
    slack0 = rig.slack_count()
    down, up = rig.cut('drive', 'logger', 2.0)
    rig.wait_until(up + 4 * NS)
    warned = rig.first_report(rig.logger, 'run_recorder',
                              lambda d: d['level'] == 1 and JOINTS in d['message'], down)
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
    lost = {JOINTS + ' inside': inside,
            JOINTS + ' outside': sum(round((b - a) / PERIOD_NS) - 1 for a, b in outside),
            SETPOINTS: missing_between(setpoints, window[0], window[1]) -
            _drive_skipped(rig, window)}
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
    assert lost[SETPOINTS] == 0
    # Slack events and tracking error are printed, not asserted: this link carries nothing the
    # robot needs, and today's wall-clock stream goes slack on a late setpoint (issue 10).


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


@NEEDS_STREAM
def test_planner_host_gone_for_good(rig):
    """Every planner process killed mid-ellipse: the watchdog reports it, the robot rests."""
    _periodic(rig)
    slack0 = rig.slack_count()
    killed = rig.kill_host('planner')
    rig.wait_until(killed + 8 * NS)
    detect = {'simulator watchdog': rig.first_report(rig.drive, 'winch_simulator', _tripped,
                                                     killed)}
    figures = rig.figures('planner host gone', killed, {}, detect, slack0)
    print(f'\n{figures.text()}')
    assert detect['simulator watchdog'] is not None and detect['simulator watchdog'] < 1.0
    assert figures.slack_events == 0
    assert figures.end_speed_m_s < 1e-3 and figures.end_from_center_m < 0.01
