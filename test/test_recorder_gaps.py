"""
Gap detection of the run recorder (issue 13): the rule on a fake clock, then a real node.

The rule (cspr_dynamic_traj/bag/gaps.py): a topic whose header stamps show a steady stream
and whose messages stop arriving for 10 of its periods, and at least 0.5 s, has a gap;
event topics (no header, or irregular stamps) are never flagged. The node reports a gap in
its log, on /diagnostics (WARN while silent) and in the bag, on a topic of its own
(``<recorder>/gaps``, YAML strings).
"""

import time

from conftest import new_domain_id, spin_for
from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.gaps import GAP_MIN_S, GapDetector, NS
from cspr_dynamic_traj.bag.reader import deserialize, open_bag
import yaml

ensure_ament_prefix_path()

MS = 1_000_000


def _feed(detector: GapDetector, topic: str, times_ns, stamps_ns=None) -> list:
    """Feed arrivals (stamped as they arrive, or by ``stamps_ns``); return gaps opened."""
    opened = []
    for k, t in enumerate(times_ns):
        opened += [(t, g) for g in detector.check(t)]
        detector.arrival(topic, t, t if stamps_ns is None else stamps_ns[k])
    return opened


def test_steady_topic_silent_two_seconds_is_one_gap():
    """500 Hz for 3 s, 2 s of silence: opened once 0.5 s are up, closed, ~999 missing."""
    detector = GapDetector()
    before = [k * 2 * MS for k in range(1500)]
    _feed(detector, '/js', before)
    assert detector.watched() == ['/js']
    last = before[-1]
    assert detector.check(last + int(0.49 * NS)) == []
    opened = detector.check(last + int(0.51 * NS))
    assert [g.topic for g in opened] == ['/js'] and opened[0].end_ns is None
    assert detector.check(last + NS) == []  # reported once
    assert 'no message on /js for 1.00 s' in detector.open_gaps()[0].text(last + NS)
    ended = detector.arrival('/js', last + 2 * NS, last + 2 * NS)
    assert ended.start_ns == last and ended.end_ns == last + 2 * NS
    assert ended.duration_s() == 2.0 and ended.missing() == 999
    assert ended.to_dict()['open'] is False and not detector.open_gaps()
    after = [last + 2 * NS + k * 2 * MS for k in range(1, 200)]
    assert _feed(detector, '/js', after) == [] and len(detector.all_gaps()) == 1
    print(f'\ngaps: {ended.text()}')


def test_jitter_and_stalls_below_the_floor_are_no_gap():
    """Taken in bursts (a busy recorder: 20 at once every 40 ms), 0.2 s stalls: no gap."""
    detector = GapDetector()
    times, t = [], 0
    for k in range(4000):
        t += 2000 if k % 20 else 40 * MS - 19 * 2000
        if k % 500 == 499:
            t += int(0.2 * NS)  # a stall: the callbacks ran 0.2 s late
        times.append(t)
    stamps = [k * 2 * MS for k in range(4000)]  # what the publisher stamped: its grid
    assert _feed(detector, '/js', times, stamps) == [] and detector.all_gaps() == []
    assert detector.watched() == ['/js'] and 0.2 < GAP_MIN_S
    assert detector.topics['/js'].period_ns() == 2 * MS  # the stamps' period, not arrivals'
    # Judged by the same bursty arrivals, its period would be 2 us, its missing count x1000.
    by_arrival = GapDetector()
    _feed(by_arrival, '/js', times)
    assert by_arrival.topics['/js'].period_ns() == 2000


def test_a_silence_with_stamps_following_on_is_a_delay_not_a_gap():
    """0.8 s without messages, then the next stamp follows on: reported live, then no gap."""
    detector = GapDetector()
    times = [k * 2 * MS for k in range(1500)]
    _feed(detector, '/js', times)
    late = times[-1] + int(0.8 * NS)
    assert [g.topic for g in detector.check(late - MS)] == ['/js']  # silent: said so live
    # The recorder stalled: the messages were queued, their stamps on the grid.
    assert detector.arrival('/js', late, times[-1] + 2 * MS) is None
    assert detector.delays() == 1 and not detector.all_gaps() and not detector.open_gaps()


def test_event_topics_are_never_flagged():
    """A 30 Hz slack-event storm (no header) or irregular stamps, then quiet: never a gap."""
    detector = GapDetector()
    storm = [k * 33 * MS for k in range(300)]
    for t in storm:
        detector.arrival('/slack', t)  # std_msgs/String: no stamp
    irregular = [k * 20 * MS + (k * 7919 % 7) * 9 * MS for k in range(300)]
    _feed(detector, '/diagnostics', irregular)
    assert detector.check(storm[-1] + 100 * NS) == [] and detector.watched() == []


def test_slow_steady_topic_needs_ten_periods():
    """2 Hz: a 2 s pause is within ten periods (no gap); a 6 s one is a gap."""
    detector = GapDetector()
    times = [k * NS // 2 for k in range(40)]
    _feed(detector, '/diag', times)
    assert detector.arrival('/diag', times[-1] + 2 * NS, times[-1] + 2 * NS) is None
    resumed = [times[-1] + 2 * NS + k * NS // 2 for k in range(1, 5)]
    _feed(detector, '/diag', resumed)
    gap = detector.arrival('/diag', resumed[-1] + 6 * NS, resumed[-1] + 6 * NS)
    assert gap is not None and gap.duration_s() == 6.0 and gap.missing() == 11


def test_run_recorder_reports_a_gap_in_log_diagnostics_and_bag(tmp_path):
    """A real RunRecorder: 200 Hz, 1.5 s of silence, 200 Hz: the gap in diagnostics and bag."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from cspr_dynamic_traj.bag.run_recorder import RunRecorder
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=new_domain_id())
    executor = SingleThreadedExecutor(context=context)
    node = rclpy.create_node('gap_source', context=context)
    pub = node.create_publisher(JointState, '/cspr/joint_states', 10)

    def publish() -> None:
        msg = JointState(name=['cable_1'], position=[1.0])
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)
    statuses = []
    node.create_subscription(DiagnosticArray, '/diagnostics',
                             lambda m: statuses.extend(m.status), 100)
    recorder = RunRecorder(tmp_path / 'bag', ['/cspr/joint_states:sensor_msgs/msg/JointState'],
                           context=context, reception_stamps=False)
    for item in (node, recorder):
        executor.add_node(item)
    silent = {'from': None, 'to': None}
    node.create_timer(0.005, lambda: None if silent['from'] is not None and
                      silent['from'] <= time.monotonic() < silent['to'] else publish())

    def spin(seconds: float) -> None:
        spin_for(executor, seconds)
    try:
        spin(2.0)  # discovery, then 20 intervals to be watched
        silent.update({'from': time.monotonic(), 'to': time.monotonic() + 1.5})
        spin(1.5)
        warned = [s for s in statuses if s.name.endswith('run_recorder: recording') and
                  s.level == b'\x01']
        spin(1.0)
    finally:
        recorder.destroy_node()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert warned and warned[0].message.startswith('no message on /cspr/joint_states for')
    ok = [s for s in statuses if s.name.endswith('run_recorder: recording')][-1]
    values = {kv.key: kv.value for kv in ok.values}
    assert ok.level == b'\x00' and values['gaps'] == '1', values
    assert values['topics watched for gaps'] == '/cspr/joint_states'
    with open_bag(tmp_path / 'bag') as bag:
        gaps = [yaml.safe_load(deserialize(m.type, m.data).data)
                for m in bag.messages(['/run_recorder/gaps'])]
        count = bag.topics['/cspr/joint_states'].count
    print(f'\ngaps: run_recorder: WARN {warned[0].message!r}; then {values["last gap"]!r}; '
          f'in the bag: {gaps}; {count} joint states recorded')
    assert len(gaps) == 1 and gaps[0]['topic'] == '/cspr/joint_states' and not gaps[0]['open']
    assert 1.4 < gaps[0]['duration_s'] < 2.0 and 200 < gaps[0]['missing'] < 400
