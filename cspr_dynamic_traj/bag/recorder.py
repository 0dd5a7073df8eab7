"""
Record ROS 2 topics to a rosbag2 MCAP bag.

``Recorder`` is the ROS-free core: it takes raw (CDR) messages, writes them with
``BagWriter`` and, inside ``handle_signals()``, turns SIGINT/SIGTERM into a clean
stop so the bag gets its summary. The node ``run_recorder`` (``run_recorder.RunRecorder``,
the only part that needs rclpy) subscribes raw to the requested topics with QoS adapted to
each publisher's offer, so transient-local topics are recorded latched, and feeds this
core; ``record_cli`` is the ``cspr-traj record`` subcommand.
"""

from contextlib import contextmanager
import os
from pathlib import Path
import signal
import threading
import time
from typing import Any, Callable, Iterable, Iterator, Optional, Sequence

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
