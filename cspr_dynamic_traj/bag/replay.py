"""
Replay a bag through ROS 2 with its original timing, like ``ros2 bag play``.

Messages are published as the raw CDR bytes stored in the bag, on publishers whose
QoS is rosbag2's adaptation of the recorded offers (a latched topic stays latched).
Timing follows the recorded log times scaled by ``rate``, against absolute deadlines
so that no delay accumulates. The player sleeps until ``spin_window_s`` before a
deadline and busy-waits the rest: a sleeping thread can wake milliseconds late (tens
of milliseconds on a loaded VM), a spinning one is on time to a few microseconds, at
the cost of one busy core while messages are less than ``spin_window_s`` apart. With
``clock=True`` it also publishes ``/clock`` (rosgraph_msgs/msg/Clock) at
``clock_rate_hz`` with the bag time, for nodes running with ``use_sim_time``.

Replaying next to a live system must not drive it: before publishing, ``cspr-traj replay``
watches the ROS graph and refuses a topic that already has a publisher other than a replay
(``live_publishers``), unless the topics go under another namespace (``remap_prefix``) or
the user forces it. A replay's node is named ``cspr_bag_replay_<pid>`` (``is_replay_node``),
so that two replays do not refuse each other and a subscriber can tell a replay from the
node whose topic it plays.

This module imports rclpy only when a ``Replayer`` is built, so ``register_cli``
costs nothing for commands that do not replay.
"""

import argparse
from dataclasses import dataclass
import os
import re
import sys
import threading
import time
from typing import Any, Callable, Iterable, Optional

from cspr_dynamic_traj.bag import qos as bag_qos
from cspr_dynamic_traj.bag import subcommand
from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.errors import BagError
from cspr_dynamic_traj.bag.reader import Bag
from cspr_dynamic_traj.bag.reader import get_message_class
from cspr_dynamic_traj.bag.reader import open_bag
from cspr_dynamic_traj.wire import stamp_parts

REPLAY_NODE_PREFIX = 'cspr_bag_replay'
# Nodes that replay bags: this package's and rosbag2's (``ros2 bag play``).
REPLAY_NODE_PATTERN = re.compile(rf'^({REPLAY_NODE_PREFIX}(_\w*)?|rosbag2_player)$')
# Every node publishes these two: they would refuse every replay, and they drive nothing.
GRAPH_TOPICS = ('/rosout', '/parameter_events')
# The graph a new participant sees fills in over discovery: watch it at least this long,
# until it stayed unchanged for GRAPH_QUIET_S, but no longer than GRAPH_WAIT_MAX_S.
# A live participant that missed the new one's initial announcements (5 in its first
# 0.5 s) is seen at its next periodic one, every 3 s (Fast DDS's default): at load 6 on 2
# cores the live pair showed up 2.4-2.5 s after the replay's node was made, and a replay
# watching 2.5 s published into it. The minimum covers a whole period and a loaded
# scheduler.
GRAPH_WAIT_MIN_S = 4.0
GRAPH_QUIET_S = 1.0
GRAPH_WAIT_MAX_S = 8.0
# A graph with no other node is trusted only after this long: under load, discovery of a
# live pair can take longer than the quiet period of a graph that has shown nothing yet.
GRAPH_EMPTY_S = 5.0
EXIT_REFUSED = 3
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'  # rmw's name for an endpoint of a node not yet known
DEFAULT_CLOCK_RATE_HZ = 40.0
DEFAULT_SPIN_WINDOW_S = 0.05
DEFAULT_MAX_LATENESS_S = 0.002


@dataclass
class ReplayStats:
    """What a replay did: messages, worst lateness, schedule slips after stalls."""

    published: int = 0
    max_lateness_ns: int = 0
    slips: int = 0
    slipped_ns: int = 0


def check_topics(bag: Bag, topics: Optional[Iterable[str]]) -> Optional[list[str]]:
    """Return the requested topics, or raise BagError naming the bag's topics."""
    if topics is None:
        return None
    wanted = list(dict.fromkeys(topics))
    known = bag.topics
    for name in wanted:
        if name not in known:
            listing = ', '.join(sorted(known)) or 'none'
            raise BagError(f'{bag.path}: topic {name} is not in the bag (topics: {listing})')
    return wanted


def replay_node_name() -> str:
    """Return the node name of a replay process: marked as a replay, unique on the host."""
    return f'{REPLAY_NODE_PREFIX}_{os.getpid()}'


def is_replay_node(name: str) -> bool:
    """Whether a node name (without namespace) is a bag replay's (ours or rosbag2's)."""
    return bool(REPLAY_NODE_PATTERN.match(name))


def normalize_prefix(prefix: str) -> str:
    """Return ``prefix`` as an absolute namespace (``replay`` -> ``/replay``), or raise."""
    from cspr_dynamic_traj.ros.names import normalize_namespace
    try:
        return normalize_namespace(prefix, '--remap-prefix')
    except ValueError as err:
        raise BagError(str(err)) from None


def remap(name: str, prefix: str) -> str:
    """Return the topic ``name`` under the namespace ``prefix`` ('' leaves it as it is)."""
    return prefix + name if prefix else name


def topics_to_publish(bag: Bag, topics: Optional[Iterable[str]], remap_prefix: str = '',
                      clock: bool = False) -> list[str]:
    """Return the names a replay of ``bag`` publishes on, after remapping."""
    wanted = check_topics(bag, topics)
    names = [n for n in bag.topics if wanted is None or n in wanted]
    if clock:
        names.append('/clock')
    return [remap(n, remap_prefix) for n in names]


def live_publishers(node: Any, topics: Iterable[str]) -> list[tuple[str, str]]:
    """Return (topic, node) for every publisher of ``topics`` that is not a replay's."""
    found = []
    own = node.get_fully_qualified_name()
    for topic in topics:
        if topic in GRAPH_TOPICS:
            continue
        for info in node.get_publishers_info_by_topic(topic):
            who = f'{info.node_namespace.rstrip("/")}/{info.node_name}'
            if who != own and not is_replay_node(info.node_name):
                found.append((topic, who))
    return found


def watch_for_live_publishers(
    node: Any, topics: Iterable[str], stop: Optional[threading.Event] = None,
    min_s: float = GRAPH_WAIT_MIN_S, quiet_s: float = GRAPH_QUIET_S,
    max_s: float = GRAPH_WAIT_MAX_S,
) -> list[tuple[str, str]]:
    """Watch the graph until discovery has filled it in; return the live publishers."""
    topics = list(topics)
    start = changed = time.monotonic()
    seen, found = None, []
    while stop is None or not stop.is_set():
        found = live_publishers(node, topics)
        now = time.monotonic()
        # An endpoint is often discovered before its node's name: that is a change too.
        nodes = sorted(node.get_node_names_and_namespaces())
        graph = (nodes, found)
        if graph != seen:
            seen, changed = graph, now
        named = all(UNKNOWN_NODE not in who for _, who in found)
        others = len(nodes) > 1 or now - start >= GRAPH_EMPTY_S
        if now - start >= max_s or (now - start >= min_s and now - changed >= quiet_s and
                                    named and others):
            break
        time.sleep(0.05)
    # Named nodes first, then by topic: the refusal names a node where it can.
    return sorted(found, key=lambda item: (UNKNOWN_NODE in item[1], item))


def refusal(live: list[tuple[str, str]]) -> str:
    """Return the one-line refusal naming the first live topic and its node."""
    topic, who = live[0]
    if UNKNOWN_NODE in who:
        who = 'unknown (a DDS participant that names no ROS node)'
    more = len({t for t, _ in live}) - 1
    others = f' (and {more} more topic{"s" if more > 1 else ""})' if more else ''
    return (f'{topic} already has a publisher that is not a replay, node {who}{others}: '
            'refusing to publish into a live system; --remap-prefix NS publishes under '
            'another namespace, --force publishes anyway')


class Replayer:
    """Publish a bag's messages through ``node`` with the recorded timing and QoS."""

    def __init__(
        self, node: Any, bag: Bag | str | os.PathLike, *, rate: float = 1.0,
        topics: Optional[Iterable[str]] = None, loop: bool = False, clock: bool = False,
        clock_rate_hz: float = DEFAULT_CLOCK_RATE_HZ,
        spin_window_s: float = DEFAULT_SPIN_WINDOW_S,
        max_lateness_s: Optional[float] = DEFAULT_MAX_LATENESS_S,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
        remap_prefix: str = '', stop: Optional[threading.Event] = None,
    ) -> None:
        if not rate > 0:
            raise BagError(f'rate must be positive, got {rate}')
        if clock and not clock_rate_hz > 0:
            raise BagError(f'clock rate must be positive, got {clock_rate_hz}')
        self.node = node
        self.bag = bag if isinstance(bag, Bag) else open_bag(bag)
        self.topics = check_topics(self.bag, topics)
        self.rate = float(rate)
        self.loop = loop
        self.remap_prefix = normalize_prefix(remap_prefix) if remap_prefix else ''
        self._now = monotonic_ns
        # Shared with a signal handler, if given: a stop request ends play() at once.
        self._stop = threading.Event() if stop is None else stop
        self._clock_period_ns = int(1e9 / clock_rate_hz)
        self._spin_window_ns = int(max(spin_window_s, 0.0) * 1e9)
        self._max_lateness_ns = None if max_lateness_s is None else int(max_lateness_s * 1e9)
        self.stats = ReplayStats()
        self.publishers = self._make_publishers()
        self._clock_pub = self._make_clock_publisher() if clock else None
        self._next_tick = 0
        self._origin = (0, 0)  # (wall ns, bag ns) of the current pass
        self._last_clock_ns = 0

    # -- setup -------------------------------------------------------------------------
    def _make_publishers(self) -> dict[str, Any]:
        publishers = {}
        for name, info in self.bag.topics.items():
            if self.topics is not None and name not in self.topics:
                continue
            offers = bag_qos.from_yaml(info.qos_yaml)
            profile = bag_qos.to_qos_profile(bag_qos.adapt_offer_to_recorded_offers(offers))
            publishers[name] = self.node.create_publisher(
                get_message_class(info.type), remap(name, self.remap_prefix), profile)
        return publishers

    def _make_clock_publisher(self) -> Any:
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        # Same QoS as rclcpp::ClockQoS and rclpy's TimeSource subscription.
        return self.node.create_publisher(
            Clock, remap('/clock', self.remap_prefix),
            QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))

    def wait_for_subscribers(self, timeout_s: float, count: int = 1) -> bool:
        """Wait until every topic publisher has ``count`` subscribers; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            if all(p.get_subscription_count() >= count for p in self.publishers.values()):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)

    # -- playing -----------------------------------------------------------------------
    def stop(self) -> None:
        """Make ``play()`` return as soon as possible (thread-safe)."""
        self._stop.set()

    def _running(self) -> bool:
        if self._stop.is_set():
            return False
        context = getattr(self.node, 'context', None)
        return context is None or context.ok()

    def play(self) -> int:
        """Publish the bag (repeatedly if ``loop``) and return the number of messages."""
        published = 0
        while self._running():
            count = self._play_once()
            published += count
            if not self.loop or count == 0:
                break
        return published

    def _play_once(self) -> int:
        published = 0
        for message in self.bag.messages(self.topics):
            if published == 0:
                self._origin = (self._now(), message.log_time_ns)
                self._next_tick = self._origin[0]
                self._last_clock_ns = 0  # a new pass (loop) starts the clock again
            target = self._origin[0] + int((message.log_time_ns - self._origin[1]) / self.rate)
            if not self._wait_until(target, message.log_time_ns):
                break
            self._account_lateness(self._now() - target)
            self.publishers[message.topic].publish(message.data)
            published += 1
        self.stats.published += published
        return published

    def _account_lateness(self, lateness_ns: int) -> None:
        self.stats.max_lateness_ns = max(self.stats.max_lateness_ns, lateness_ns)
        if self._max_lateness_ns is not None and lateness_ns > self._max_lateness_ns:
            # Slip the schedule rather than burst the backlog: one stretched gap instead
            # of many squeezed ones, and every later gap as recorded.
            wall0, bag0 = self._origin
            self._origin = (wall0 + lateness_ns, bag0)
            self.stats.slips += 1
            self.stats.slipped_ns += lateness_ns

    def _bag_time(self, wall_ns: int) -> int:
        wall0, bag0 = self._origin
        return bag0 + int((wall_ns - wall0) * self.rate)

    def _publish_clock(self, wall_ns: int, next_stamp_ns: int) -> None:
        from rosgraph_msgs.msg import Clock
        # Never past the message still to come, never backwards (e.g. across a slip).
        stamp = max(min(self._bag_time(wall_ns), next_stamp_ns), self._last_clock_ns)
        self._last_clock_ns = stamp
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = stamp_parts(stamp)
        self._clock_pub.publish(msg)

    def _wait_until(self, target_ns: int, stamp_ns: int) -> bool:
        while self._running():
            now = self._now()
            if self._clock_pub is not None and now >= self._next_tick:
                self._publish_clock(now, stamp_ns)
                self._next_tick = max(self._next_tick + self._clock_period_ns, now)
                continue
            wake = target_ns if self._clock_pub is None else min(target_ns, self._next_tick)
            delta = wake - now
            if delta <= 0:
                return True
            if delta > self._spin_window_ns:
                # Bounded so that stop() and context shutdown are noticed promptly.
                time.sleep(min(delta - self._spin_window_ns, 100_000_000) / 1e9)
        return False


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``replay`` command's arguments to ``parser``."""
    parser.add_argument('bag', metavar='BAG', help='bag directory or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor')
    parser.add_argument('--topics', nargs='+', metavar='T', help='only these topics')
    parser.add_argument('--loop', action='store_true', help='play again when done')
    parser.add_argument('--clock', action='store_true',
                        help=f'publish /clock at {DEFAULT_CLOCK_RATE_HZ:g} Hz (use_sim_time)')
    parser.add_argument('--delay', type=float, default=0.0, metavar='S',
                        help='seconds to wait after creating publishers (discovery)')
    parser.add_argument('--catch-up', action='store_true',
                        help='after a stall, publish the backlog at once instead of '
                        'slipping the schedule')
    parser.add_argument('--spin-window', type=float, default=DEFAULT_SPIN_WINDOW_S,
                        metavar='S', help='busy-wait this long before each message '
                        '(precise timing; 0 sleeps only, saving CPU)')
    parser.add_argument('--remap-prefix', default='', metavar='NS',
                        help='publish every topic under this namespace (/x -> NS/x)')
    parser.add_argument('--force', action='store_true',
                        help='publish even where a live node (not a replay) publishes')


def check_replayable(bag: Bag, topics: Optional[Iterable[str]]) -> None:
    """Raise BagError naming the bag unless every topic to replay is CDR of a known type."""
    wanted = None if topics is None else set(topics)
    encodings = bag.encodings
    for name, info in sorted(bag.topics.items()):
        if wanted is not None and name not in wanted:
            continue
        encoding = encodings.get(name) or 'no'
        if encoding != 'cdr':  # JSON or protobuf bytes published as CDR would be garbage
            raise BagError(f'{bag.path}: topic {name} has {encoding} message encoding; only '
                           'cdr (rosbag2) can be replayed')
        try:
            get_message_class(info.type)
        except BagError as err:
            raise BagError(f'{bag.path}: topic {name}: {err}') from None


def _open_for_replay(args: argparse.Namespace) -> Bag:
    if not args.rate > 0:
        raise BagError(f'--rate must be positive, got {args.rate}')
    args.remap_prefix = normalize_prefix(args.remap_prefix) if args.remap_prefix else ''
    bag = open_bag(args.bag)
    try:
        check_topics(bag, args.topics)
        check_replayable(bag, args.topics)
        if bag.message_count == 0:
            reason = f' ({bag.problem})' if bag.problem else ''
            raise BagError(f'{bag.path}: no complete message to replay{reason}')
    except BagError:
        bag.close()
        raise
    return bag


def run_replay(args: argparse.Namespace) -> int:
    """Run the ``replay`` command from parsed arguments; return the exit status."""
    prog = getattr(args, 'bag_prog', 'replay')
    try:
        bag = _open_for_replay(args)
    except BagError as err:
        print(f'{prog}: error: {err}', file=sys.stderr)
        return 2
    if bag.truncated:
        print(f'{prog}: warning: {bag.path}: {bag.problem}', file=sys.stderr)
    with bag:
        return _replay_with_ros(bag, args, prog)


def _replay_with_ros(bag: Bag, args: argparse.Namespace, prog: str) -> int:
    ensure_ament_prefix_path()
    import rclpy
    from rclpy.node import Node
    from cspr_dynamic_traj.ros import stop_signals
    # A signal stops play() through the shared event; the node goes and rclpy shuts down
    # after that, so nothing meets a context that is already invalid.
    with stop_signals.StopSignals() as stop:
        stop_signals.init()
        node = Node(replay_node_name())
        try:
            if not args.force:
                names = topics_to_publish(bag, args.topics, args.remap_prefix, args.clock)
                live = watch_for_live_publishers(node, names, stop.requested)
                if live:
                    print(f'{prog}: error: {refusal(live)}', file=sys.stderr)
                    return EXIT_REFUSED
            replayer = Replayer(node, bag, rate=args.rate, topics=args.topics, loop=args.loop,
                                clock=args.clock, spin_window_s=args.spin_window,
                                max_lateness_s=None if args.catch_up
                                else DEFAULT_MAX_LATENESS_S,
                                remap_prefix=args.remap_prefix, stop=stop.requested)
            stop.requested.wait(max(args.delay, 0.0))
            count = replayer.play()
            stats = replayer.stats
            print(f'{prog}: published {count} messages from {bag.path} (worst lateness '
                  f'{stats.max_lateness_ns / 1e6:.2f} ms, {stats.slips} slips)',
                  file=sys.stderr)
        except BagError as err:
            print(f'{prog}: error: {err}', file=sys.stderr)
            return 2
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
    return 0


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``replay`` subcommand to an argparse subparsers object."""
    return subcommand.register(
        subparsers, 'replay', 'replay a recorded bag through ROS 2',
        'Publish a rosbag2 MCAP bag with its original timing and QoS.', add_replay_arguments,
        run_replay)


def replay_main(argv: list[str]) -> int:
    """Run ``replay BAG [--rate R] [--topics T ...] [--loop] [--clock]``; return status."""
    return subcommand.standalone('replay', add_replay_arguments, run_replay, argv)


if __name__ == '__main__':
    sys.exit(replay_main(sys.argv[1:]))
