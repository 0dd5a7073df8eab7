"""The drive's timing parts on a fake clock: watchdog, stamp gate, latencies, clock check."""

from cspr_dynamic_traj.sim.commands import BadCommand, BadCommands, cable_order, off_clock
from cspr_dynamic_traj.sim.latency import LatencyHistogram
from cspr_dynamic_traj.sim.setpoints import parse_setpoint, Setpoint
from cspr_dynamic_traj.sim.stamp_gate import StampGate
from cspr_dynamic_traj.sim.watchdog import Watchdog
import pytest

NS = 1_000_000_000
MS = 1_000_000


def test_watchdog_is_disarmed_until_fed_then_trips_once_and_clears():
    """Silence before the first arrival is no loss; after it, one trip per outage."""
    dog = Watchdog(5 * MS)
    assert not dog.check(100 * NS) and dog.state == 'not armed'
    dog.feed(100 * NS)
    assert not dog.check(100 * NS + 5 * MS) and dog.state == 'ok'
    assert dog.check(100 * NS + 5 * MS + 1)
    assert dog.tripped and dog.tripped_at_ns == 100 * NS + 5 * MS + 1
    assert not dog.check(100 * NS + 50 * MS) and dog.trips == 1
    assert dog.feed(100 * NS + 60 * MS) and dog.state == 'ok'
    assert not dog.feed(100 * NS + 61 * MS)
    assert dog.check(100 * NS + 67 * MS) and dog.trips == 2


def test_watchdog_defers_one_late_check_never_two():
    """A check after a long gap (a busy executor) is skipped once: arrivals may be queued."""
    dog = Watchdog(5 * MS, defer_after_ns=2 * MS)
    dog.feed(0)
    assert not dog.check(1 * MS)
    assert not dog.check(20 * MS), 'the first check after a 19 ms gap is deferred'
    assert dog.check(21 * MS), 'the next one, on time, trips'
    dog.feed(30 * MS)
    assert not dog.check(32 * MS) and not dog.check(33 * MS) and not dog.tripped
    assert not dog.check(50 * MS), 'deferred: 17 ms after the previous check'
    assert dog.check(80 * MS), 'a second late check in a row is not deferred'


def test_stamp_gate_admits_steps_refuses_back_and_jumps_and_resynchronises():
    """Steps within 1 s pass; a jump is refused, then followed when the stream goes on there."""
    gate = StampGate()
    gate.reset(10 * NS)
    assert gate.admit(10 * NS + 2 * MS) == (2 * MS, 0, '')
    step, skipped, why = gate.admit(10 * NS)
    assert step is None and 'went back by 0.002 s' in why
    step, skipped, why = gate.admit(20 * NS)
    assert step is None and 'jumped by' in why
    assert gate.admit(20 * NS + 2 * MS) == (2 * MS, 20 * NS - 10 * NS - 2 * MS, '')
    assert gate.last_ns == 20 * NS + 2 * MS


def test_latency_percentiles_are_bin_edges_and_far_stamps_are_not_counted():
    """10 us bins; beyond 10 ms the largest seen; stamps more than 1 s off are another clock."""
    hist = LatencyHistogram()
    assert hist.to_dict()['latency_p50_ms'] != hist.to_dict()['latency_p50_ms']  # nan
    for latency in [15_000] * 90 + [3 * MS] * 9 + [40 * MS]:
        hist.add(latency)
    hist.add(2 * NS)
    hist.add(-2 * NS)
    hist.add(-5_000)  # a little ahead of the clock: the first bin
    assert hist.count == 101 and hist.max_ns == 40 * MS
    assert hist.percentile_ms(50.0) == pytest.approx(0.02)
    assert hist.percentile_ms(99.0) == pytest.approx(3.01)
    assert hist.percentile_ms(100.0) == pytest.approx(40.0)


@pytest.mark.parametrize('offset_ns, bad', [(0, False), (NS, False), (-NS, False),
                                            (NS + 1, True), (-NS - 1, True), (-10 ** 18, True)])
def test_off_clock_refuses_stamps_beyond_the_tolerance(offset_ns, bad):
    """Within stamp_tolerance either way is on the clock; further is another clock."""
    out = off_clock(100 * NS + offset_ns, 100 * NS, NS)
    assert (out is not None) == bad
    if bad:
        assert out.kind == 'stamp' and ('ahead of' in out.text or 'behind' in out.text)


@pytest.mark.parametrize('offset_ns, bad', [(-NS - NS // 2, False), (-2 * NS, False),
                                            (-2 * NS - 1, True), (NS, False), (NS + 1, True)])
def test_off_clock_counts_behind_from_the_robots_present(offset_ns, bad):
    """A physics 1 s behind the clock: behind by 2 s (1 s + the tolerance) is on its timeline."""
    out = off_clock(100 * NS + offset_ns, 100 * NS, NS, lag_ns=NS)
    assert (out is not None) == bad


def test_cable_order_and_bad_command_counts():
    """Names in any order map to anchor order; others are counted by kind."""
    assert cable_order(['cable_2', 'cable_3', 'cable_1']) == (2, 0, 1)
    counts = BadCommands()
    for names in (['a', 'b', 'c'], ['cable_1', 'cable_2'], ['cable_1'] * 3):
        bad = cable_order(names)
        assert isinstance(bad, BadCommand)
        counts.add(bad)
    assert counts.kinds == {'names': 2, 'sizes': 1} and counts.since_report == 3
    assert counts.by_kind() == 'names: 2, sizes: 1'
    counts.reported()
    assert counts.since_report == 0 and counts.count == 3


class _Stamp:
    def __init__(self, ns: int) -> None:
        self.sec, self.nanosec = divmod(ns, NS)


class _JointState:
    """The shape of a sensor_msgs/JointState, which parse_setpoint reads."""

    def __init__(self, stamp_ns, name, position, velocity=(), effort=()) -> None:
        self.header = type('Header', (), {'stamp': _Stamp(stamp_ns)})()
        self.name, self.position = list(name), list(position)
        self.velocity, self.effort = list(velocity), list(effort)


def test_parse_setpoint_reorders_and_defaults_rate_and_tension():
    """Permuted names are reordered; empty velocity and effort are 0 (no feed-forward)."""
    sp = parse_setpoint(_JointState(7 * NS + 5, ['cable_3', 'cable_1', 'cable_2'],
                                    [3.0, 1.0, 2.0]))
    assert sp == Setpoint(7 * NS + 5, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    bad = parse_setpoint(_JointState(0, ['cable_1', 'cable_2', 'cable_3'], [1.0, 2.0, 3.0],
                                     effort=[1.0, 2.0, 6.0]), max_tension=5.0)
    assert bad.kind == 'tensions'
