"""
The rclpy node ``run_recorder``: records topics raw into a rosbag2 bag.

It runs alone (``main``: ``python -m cspr_dynamic_traj.bag.run_recorder --ros-args ...``,
the ``run_recorder`` executable; ``run_node`` for ``cspr-traj record``) or next to other
nodes in any executor.

It subscribes with ``raw=True`` so messages are never deserialized, asks each topic's
publishers for their offered QoS (``get_publishers_info_by_topic``), stores those
offers in the bag and subscribes with rosbag2's adapted request, so a topic whose
publishers are all transient-local is recorded latched.
"""

import functools
import os
from pathlib import Path
import sys
from typing import Any, Optional, Sequence

from cspr_dynamic_traj.bag import qos as bag_qos
from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.errors import BagError
from cspr_dynamic_traj.bag.gaps import GapDetector
from cspr_dynamic_traj.bag.reader import get_message_class
from cspr_dynamic_traj.bag.recorder import default_output_dir
from cspr_dynamic_traj.bag.recorder import NODE_NAME
from cspr_dynamic_traj.bag.recorder import parse_topic_spec
from cspr_dynamic_traj.bag.recorder import Recorder
from cspr_dynamic_traj.wire import cdr_header_stamp

ensure_ament_prefix_path()

from rclpy.node import Node  # noqa: E402, I100 - needs AMENT_PREFIX_PATH set first

DEFAULT_DISCOVERY_PERIOD_S = 0.25
# rosbag2 subscribes keep-last 10; a Python callback can be held up for tens of
# milliseconds (GIL, a loaded machine), so keep a deeper reader queue to lose nothing.
SUBSCRIPTION_DEPTH = 1000
GAP_CHECK_PERIOD_S = 0.25
GAP_REPORT_PERIOD_S = 1.0
GAPS_TYPE = 'std_msgs/msg/String'


def _is_hidden(name: str) -> bool:
    return any(part.startswith('_') for part in name.split('/'))


class RunRecorder(Node):
    """rclpy node ``run_recorder``: records topics raw, with their publishers' QoS."""

    def __init__(
        self, output_dir: Optional[str | os.PathLike] = None,
        topics: Optional[Sequence[str]] = None, record_all: Optional[bool] = None,
        *, node_name: str = NODE_NAME, compression: str = 'zstd',
        discovery_period_s: float = DEFAULT_DISCOVERY_PERIOD_S,
        reception_stamps: Optional[bool] = None, **node_kwargs: Any,
    ) -> None:
        super().__init__(node_name, **node_kwargs)
        # True: log/publish times from the middleware's MessageInfo (reception and source
        # times), which only the SingleThreadedExecutor passes to a raw callback.  False:
        # the callback's clock time, so main() can spin the far cheaper EventsExecutor.
        self.reception_stamps = self._param_bool(
            'reception_stamps', True if reception_stamps is None else reception_stamps)
        output = self._param_str('output', '' if output_dir is None else str(output_dir))
        specs = self._param_list('topics', list(topics or []))
        self._record_all = self._param_bool('all', bool(record_all))
        self._wanted = dict(parse_topic_spec(s) for s in specs)
        if not self._wanted and not self._record_all:
            raise BagError('nothing to record: give topics (name:type) or set all')
        self.recorder = Recorder(output or default_output_dir(), compression)
        self._bag_subscriptions: dict[str, Any] = {}
        self._warned: set[str] = set()
        self._skipped: set[str] = set()
        self._finished = False
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._discover()
        self._discovery_timer = self.create_timer(discovery_period_s, self._on_timer)
        self._init_gap_report()
        self.get_logger().info(f'recording to {self.recorder.directory}')

    # -- parameters ----------------------------------------------------------------------
    def _param_str(self, name: str, default: str) -> str:
        return str(self.declare_parameter(name, default).value)

    def _param_bool(self, name: str, default: bool) -> bool:
        return bool(self.declare_parameter(name, default).value)

    def _param_list(self, name: str, default: list[str]) -> list[str]:
        from rclpy.exceptions import ParameterUninitializedException
        from rclpy.parameter import Parameter
        if default:
            return list(self.declare_parameter(name, default).value)
        # An empty default would be declared as a byte array: declare the type alone.
        self.declare_parameter(name, Parameter.Type.STRING_ARRAY)
        try:
            return list(self.get_parameter(name).value)
        except ParameterUninitializedException:
            return []

    # -- public API ----------------------------------------------------------------------
    @property
    def bag_directory(self) -> Path:
        """Return the directory of the bag being written."""
        return self.recorder.directory

    def recorded_topics(self) -> list[str]:
        """Return the topics subscribed so far."""
        return sorted(self._bag_subscriptions)

    def finish(self) -> None:
        """Stop subscribing and finish the bag (idempotent)."""
        if self._finished:
            return
        self._finished = True
        self.destroy_timer(self._discovery_timer)
        for subscription in self._bag_subscriptions.values():
            self.destroy_subscription(subscription)
        self._finish_gap_report()
        self.recorder.close()
        self.get_logger().info(
            f'bag {self.recorder.directory} finished: {self.recorder.writer.message_count} '
            'messages')

    def destroy_node(self) -> None:
        """Finish the bag, then destroy the node."""
        self.finish()
        super().destroy_node()

    # -- discovery and recording ---------------------------------------------------------
    def _on_timer(self) -> None:
        self.recorder.tick()
        self._discover()

    def _candidates(self) -> dict[str, str]:
        found = dict(self._wanted)
        if self._record_all:
            for name, types in self.get_topic_names_and_types():
                if name in found or _is_hidden(name):
                    continue
                if len(types) == 1:
                    found[name] = types[0]
                else:
                    self._warn_once(name, f'{name} has several types {types}: not recorded')
        return found

    def _discover(self) -> None:
        if self._finished:
            return
        for name, type_name in self._candidates().items():
            if name in self._bag_subscriptions or name in self._skipped:
                continue
            try:
                self._try_subscribe(name, type_name)
            except BagError as err:
                # A type this Python cannot load must not stop the other topics.
                self._skipped.add(name)
                self.get_logger().warning(f'not recording {name}: {err}')

    def _try_subscribe(self, name: str, type_name: str) -> None:
        infos = self.get_publishers_info_by_topic(name)
        offers = [bag_qos.normalize_profile(i.qos_profile) for i in infos
                  if _same_type(i.topic_type, type_name)]
        if not offers:
            # The offered QoS is part of the recording, so wait for a publisher.
            self._warn_once(name, f'waiting for a publisher of {name} ({type_name})')
            return
        msg_class = get_message_class(type_name)
        request = bag_qos.adapt_request_to_offers(offers)
        request['depth'] = SUBSCRIPTION_DEPTH
        self.recorder.add_topic(name, type_name, bag_qos.to_yaml(offers))
        callback = self._on_message if self.reception_stamps else self._on_message_now
        self._bag_subscriptions[name] = self.create_subscription(
            msg_class, name, functools.partial(callback, name),
            bag_qos.to_qos_profile(request), raw=True)
        self.get_logger().info(f'subscribed to {name} ({type_name}, {len(offers)} publishers)')

    def _on_message(self, topic: str, data: bytes, info: Any) -> None:
        stamp = int(info.get('received_timestamp', 0) or 0) if info else 0
        if not stamp or self._sim_time:
            stamp = self.get_clock().now().nanoseconds
        source = int(info.get('source_timestamp', 0) or 0) if info else 0
        self.recorder.record(topic, data, stamp, source or stamp)
        self._gap_arrival(topic, data, stamp)

    def _on_message_now(self, topic: str, data: bytes) -> None:
        stamp = self.get_clock().now().nanoseconds
        self.recorder.record(topic, data, stamp, stamp)
        self._gap_arrival(topic, data, stamp)

    # -- gaps (bag/gaps.py): log, /diagnostics and a topic of their own in the bag -------
    def _init_gap_report(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        self._gaps = GapDetector()
        self._gaps_topic = f'{self.get_fully_qualified_name()}/gaps'
        self._gap_diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._gap_timer = self.create_timer(GAP_CHECK_PERIOD_S, self._check_gaps)
        self._gap_reported_ns = 0
        self._stamped: dict[str, bool] = {}

    def _gap_arrival(self, topic: str, data: bytes, arrival_ns: int) -> None:
        stamped = self._stamped.get(topic)
        if stamped is None:
            stamped = self._stamped[topic] = self._has_header(topic)
        ended = self._gaps.arrival(topic, arrival_ns, cdr_header_stamp(data) if stamped else None)
        if ended is not None:
            self.get_logger().warning(ended.text())
            self._record_gap(ended)
            self._publish_gap_status(arrival_ns)

    def _has_header(self, topic: str) -> bool:
        """Whether the topic's type starts with a std_msgs/Header (its stamps show its rate)."""
        type_name = self._wanted.get(topic) or {
            n: t[0] for n, t in self.get_topic_names_and_types() if t}.get(topic)
        try:
            fields = get_message_class(type_name).get_fields_and_field_types()
        except (BagError, AttributeError, TypeError):
            return False
        return next(iter(fields.values()), '') == 'std_msgs/Header'

    def _check_gaps(self) -> None:
        if self._finished:
            return
        now_ns = self.get_clock().now().nanoseconds
        opened = self._gaps.check(now_ns)
        for gap in opened:
            self.get_logger().warning(gap.text(now_ns))
        if opened or now_ns - self._gap_reported_ns >= GAP_REPORT_PERIOD_S * 1e9:
            self._publish_gap_status(now_ns)

    def _record_gap(self, gap: Any, now_ns: Optional[int] = None) -> None:
        """Write one gap into the bag as YAML on the recorder's own gaps topic."""
        from rclpy.serialization import serialize_message
        from std_msgs.msg import String
        import yaml
        if not self.recorder.writer.has_topic(self._gaps_topic):
            self.recorder.add_topic(self._gaps_topic, GAPS_TYPE)
        stamp = gap.end_ns or now_ns or self.get_clock().now().nanoseconds
        text = yaml.safe_dump(gap.to_dict(now_ns), sort_keys=False)
        self.recorder.record(self._gaps_topic, serialize_message(String(data=text)), stamp)

    def _publish_gap_status(self, now_ns: int) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        self._gap_reported_ns = now_ns
        silent = self._gaps.open_gaps()
        gaps = self._gaps.all_gaps()
        values = {'bag': str(self.recorder.directory),
                  'messages': str(self.recorder.writer.message_count),
                  'topics watched for gaps': ', '.join(self._gaps.watched()) or 'none yet',
                  'gaps': str(len(gaps)), 'silent now': ', '.join(g.topic for g in silent),
                  'silences without loss': str(self._gaps.delays()),
                  'last gap': gaps[-1].text(now_ns) if gaps else 'none'}
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if silent else DiagnosticStatus.OK,
            name=f'{self.get_fully_qualified_name()}: recording',
            message=silent[0].text(now_ns) if silent else 'recording',
            hardware_id='cspr_run_recorder',
            values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._gap_diag_pub.publish(msg)

    def _finish_gap_report(self) -> None:
        """Record the gaps still open when the recording ends, and log the total."""
        now_ns = self.get_clock().now().nanoseconds
        for gap in self._gaps.open_gaps():
            self._record_gap(gap, now_ns)
        closed, silent = self._gaps.closed, self._gaps.open_gaps()
        if closed:
            self.get_logger().warning(f'{len(closed)} gap(s) in {self.recorder.directory}: ' +
                                      '; '.join(g.text() for g in closed))
        if silent:
            # Usually the publishers stopped first; a link cut at the end looks the same.
            self.get_logger().info(
                'silent at the end of the recording: ' +
                ', '.join(f'{g.topic} for {g.duration_s(now_ns):.2f} s' for g in silent))

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().info(text)


def _same_type(offered: str, wanted: str) -> bool:
    def full(name: str) -> str:
        parts = name.split('/')
        return '/'.join((parts[0], 'msg', parts[1])) if len(parts) == 2 else name
    return full(offered) == full(wanted)


def main(args: Optional[list[str]] = None) -> int:
    """Run ``run_recorder`` (parameters: output, topics, all) until SIGINT/SIGTERM."""
    return run_node(args, {})


def run_node(ros_args: Optional[list[str]], kwargs: dict, prog: str = NODE_NAME) -> int:
    """Spin a ``RunRecorder(**kwargs)`` until SIGINT/SIGTERM; 2 on a BagError, else 0."""
    ensure_ament_prefix_path()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from cspr_dynamic_traj.ros import stop_signals
    from cspr_dynamic_traj.ros.spin import events_executor, spin_until_shutdown
    # The signal only asks the spin loop to stop: the bag is finished, and its last line
    # logged, while the context is still valid; rclpy shuts down after that.
    with stop_signals.StopSignals() as stop:
        stop_signals.init(ros_args)
        node = None
        try:
            # A run's dozen 1 kHz topics: the EventsExecutor takes them at 0.6x the CPU of
            # the SingleThreadedExecutor, whose MessageInfo only reception_stamps:=true
            # asks for.
            kwargs.setdefault('reception_stamps', False)
            node = RunRecorder(**kwargs)
            if node.reception_stamps:
                executor = SingleThreadedExecutor(context=node.context)
            else:
                executor = events_executor(node)
            spin_until_shutdown(node, executor, stop.requested.is_set)
        except BagError as err:
            print(f'{prog}: error: {err}', file=sys.stderr)
            return 2
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
