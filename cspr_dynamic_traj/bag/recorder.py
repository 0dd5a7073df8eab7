"""
Record ROS 2 topics to a rosbag2 MCAP bag.

``Recorder`` is the ROS-free core: it takes raw (CDR) messages, writes them with
``BagWriter`` and, inside ``handle_signals()``, turns SIGINT/SIGTERM into a clean
stop so the bag gets its summary. ``RunRecorder`` (defined in ``run_recorder`` and
importable from here; only it needs rclpy) is the node ``run_recorder`` that
subscribes raw to the requested topics with QoS adapted to each publisher's offer,
so transient-local topics are recorded latched, and feeds the core. It runs alone
through ``main()`` or next to other nodes in any executor.
"""

import argparse
from contextlib import contextmanager
import os
from pathlib import Path
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterable, Iterator, Optional, Sequence

from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.errors import BagError
from cspr_dynamic_traj.bag.writer import BagWriter
from cspr_dynamic_traj.bag.writer import DEFAULT_CHUNK_SIZE
from cspr_dynamic_traj.bag.writer import DEFAULT_FLUSH_INTERVAL_S

NODE_NAME = 'run_recorder'


def parse_topic_spec(spec: str) -> tuple[str, str]:
    """Split ``/topic:pkg/msg/Type`` into (topic, type); raise BagError if malformed."""
    name, sep, type_name = spec.strip().partition(':')
    if not sep or not name.startswith('/') or type_name.count('/') not in (1, 2):
        raise BagError(f'bad topic spec {spec!r}: expected /topic:pkg/msg/Type')
    return name, type_name


def default_output_dir() -> Path:
    """Return ``cspr_run_<local time>`` in the working directory (like rosbag2's name)."""
    return Path(time.strftime('cspr_run_%Y_%m_%d-%H_%M_%S'))


class Recorder:
    """ROS-free recording core: raw messages in, a finished rosbag2 bag out."""

    def __init__(
        self, directory: str | os.PathLike, compression: str = 'zstd',
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: Optional[float] = DEFAULT_FLUSH_INTERVAL_S,
        clock_ns: Callable[[], int] = time.time_ns,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        self.writer = BagWriter(directory, compression, chunk_size, flush_interval_s, monotonic)
        self._clock_ns = clock_ns
        self._lock = threading.Lock()
        self.stop_requested = threading.Event()

    @property
    def directory(self) -> Path:
        """Return the bag directory."""
        return self.writer.directory

    @property
    def closed(self) -> bool:
        """Whether the bag is finished."""
        return self.writer.closed

    def add_topic(self, name: str, type_name: str, qos_yaml: str = '') -> None:
        """Declare a topic before recording its messages."""
        with self._lock:
            self.writer.add_topic(name, type_name, qos_yaml)

    def record(
        self, topic: str, data: bytes, log_time_ns: Optional[int] = None,
        publish_time_ns: Optional[int] = None,
    ) -> bool:
        """Write one raw message (log time defaults to now); False once closed."""
        with self._lock:
            if self.writer.closed:
                return False
            stamp = self._clock_ns() if log_time_ns is None else log_time_ns
            self.writer.write(topic, data, stamp, publish_time_ns)
            return True

    def tick(self) -> None:
        """Flush buffered data older than the flush interval (call periodically)."""
        with self._lock:
            if not self.writer.closed:
                self.writer.tick()

    def request_stop(self, *_: Any) -> None:
        """Ask the recording loop to stop; safe from a signal handler."""
        self.stop_requested.set()

    @contextmanager
    def handle_signals(
        self, signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM),
    ) -> Iterator['Recorder']:
        """Within the block, SIGINT/SIGTERM request a stop; close the bag on exit (main thread)."""
        # The handler only sets a flag: closing the file from inside a signal handler
        # could interleave with a write that the main thread has half done.
        previous = {sig: signal.signal(sig, self.request_stop) for sig in signals}
        try:
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            self.close()

    def run(self, messages: Iterable[tuple[str, bytes, Optional[int]]]) -> int:
        """Record (topic, data, log_time_ns) items until exhausted or a stop; return count."""
        count = 0
        for topic, data, stamp in messages:
            if self.stop_requested.is_set():
                break
            count += self.record(topic, data, stamp)
        return count

    def close(self) -> None:
        """Finish the bag: last chunk, summary and metadata.yaml (idempotent)."""
        with self._lock:
            self.writer.close()

    def __enter__(self) -> 'Recorder':
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()


def __getattr__(name: str) -> Any:
    # Lazy so that the core and the CLI registration import without rclpy.
    if name == 'RunRecorder':
        from cspr_dynamic_traj.bag.run_recorder import RunRecorder
        return RunRecorder
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def main(args: Optional[list[str]] = None) -> int:
    """Run ``run_recorder`` (parameters: output, topics, all) until SIGINT/SIGTERM."""
    return _run_node(args, {})


def _run_node(ros_args: Optional[list[str]], kwargs: dict, prog: str = NODE_NAME) -> int:
    ensure_ament_prefix_path()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from cspr_dynamic_traj.ros import stop_signals
    # The signal only asks the spin loop to stop: the bag is finished, and its last line
    # logged, while the context is still valid; rclpy shuts down after that.
    with stop_signals.StopSignals() as stop:
        stop_signals.init(ros_args)
        from cspr_dynamic_traj.bag.run_recorder import RunRecorder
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
                from cspr_dynamic_traj.ros.spin import events_executor
                executor = events_executor(node)
            stop_signals.spin_until_stopped(node, executor, stop.requested)
        except BagError as err:
            print(f'{prog}: error: {err}', file=sys.stderr)
            return 2
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return 0


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``record`` command's arguments to ``parser``."""
    parser.add_argument('out_dir', metavar='OUT_DIR', help='bag directory to create')
    parser.add_argument('--topics', nargs='+', default=[], metavar='NAME:TYPE',
                        help='topics to record, e.g. /cspr/cable_setpoints:'
                             'sensor_msgs/msg/JointState')
    parser.add_argument('--all', action='store_true', help='record every visible topic')
    parser.add_argument('--compression', choices=('zstd', 'lz4', 'none'), default='zstd')


def run_record(args: argparse.Namespace) -> int:
    """Run the ``record`` command from parsed arguments; return the exit status."""
    prog = getattr(args, 'bag_prog', 'record')
    try:
        for spec in args.topics:
            parse_topic_spec(spec)
        if not args.topics and not args.all:
            raise BagError('nothing to record: give --topics NAME:TYPE ... or --all')
    except BagError as err:
        print(f'{prog}: error: {err}', file=sys.stderr)
        return 2
    return _run_node(None, {'output_dir': args.out_dir, 'topics': args.topics,
                            'record_all': args.all, 'compression': args.compression}, prog)


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``record`` subcommand to an argparse subparsers object."""
    parser = subparsers.add_parser(
        'record', help='record ROS 2 topics to a rosbag2 (MCAP) bag',
        description='Record topics to a rosbag2 MCAP bag until Ctrl-C / SIGTERM.')
    add_record_arguments(parser)
    parser.set_defaults(func=run_record, bag_prog=parser.prog)
    return parser


def record_main(argv: Optional[list[str]] = None) -> int:
    """Run ``record OUT_DIR --topics ...`` from a command line; return the exit status."""
    parser = argparse.ArgumentParser(prog='record')
    add_record_arguments(parser)
    return run_record(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main(sys.argv))
