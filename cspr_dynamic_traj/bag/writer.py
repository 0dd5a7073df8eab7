"""
Write rosbag2 bags (MCAP storage, metadata version 9) without ROS.

A bag is a directory holding ``<name>_0.mcap`` and ``metadata.yaml``, laid out as
``ros2 bag record -s mcap`` on Jazzy lays it out, so ``ros2 bag play``, Foxglove and
the ``rosbags`` library read it.

Crash safety: messages go into compressed chunks of at most ``chunk_size`` bytes (or
``flush_interval_s`` of data, whichever comes first). Each completed chunk is
handed to the kernel at once and ``metadata.yaml`` is rewritten (atomically) to count
exactly the messages in complete chunks, so a process killed with SIGKILL leaves a bag
whose metadata and every complete chunk read back. Only the summary (index and
Statistics record), written by ``close()``, is missing then.

Memory is bounded: the writer keeps the open chunk, per-topic counters and one
small index entry per flushed chunk (needed for the summary).
"""

from dataclasses import dataclass
from importlib import metadata as importlib_metadata
import os
from pathlib import Path
import threading
import time
from typing import Any, Callable, Optional

from cspr_dynamic_traj.bag import qos as bag_qos
from cspr_dynamic_traj.bag import schema as bag_schema
from cspr_dynamic_traj.bag import yamlio
from cspr_dynamic_traj.bag.errors import BagError

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
DEFAULT_CHUNK_SIZE = 1024 * 1024
DEFAULT_FLUSH_INTERVAL_S = 1.0
PACKAGE = 'cspr_dynamic_traj'


def library_identifier() -> str:
    """Return the MCAP header 'library' string naming this package and the mcap writer."""
    try:
        own = importlib_metadata.version(PACKAGE)
    except importlib_metadata.PackageNotFoundError:
        from cspr_dynamic_traj import __version__ as own  # running from a source tree
    try:
        mcap = importlib_metadata.version('mcap')
    except importlib_metadata.PackageNotFoundError:
        mcap = 'unknown'
    return f'{PACKAGE} {own}; mcap-python {mcap}'


@dataclass
class _Topic:
    name: str
    type_name: str
    qos_yaml: str
    type_hash: str
    channel_id: int
    profiles: list
    count: int = 0
    pending: int = 0


def _compression(name: str):
    from mcap.writer import CompressionType
    table = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
             'none': CompressionType.NONE, '': CompressionType.NONE}
    if name not in table:
        raise BagError(f'unknown compression {name!r} (use zstd, lz4 or none)')
    return table[name]


def _prepare_directory(directory: Path) -> None:
    try:
        if directory.exists():
            if not directory.is_dir():
                raise BagError(f'{directory}: exists and is not a directory')
            if any(directory.iterdir()):
                raise BagError(f'{directory}: bag directory exists and is not empty')
        else:
            directory.mkdir(parents=True)
    except OSError as err:
        raise BagError(f'{directory}: cannot create bag directory: {err.strerror}') from None


class BagWriter:
    """Write one rosbag2 MCAP bag; use as a context manager or call ``close()``."""

    def __init__(
        self, directory: str | os.PathLike, compression: str = 'zstd',
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: Optional[float] = DEFAULT_FLUSH_INTERVAL_S,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        from mcap.writer import Writer
        self.directory = Path(directory)
        self.mcap_path = self.directory / f'{self.directory.resolve().name}_0.mcap'
        self._flush_interval_s = flush_interval_s
        self._monotonic = monotonic
        self._lock = threading.RLock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._start_ns: Optional[int] = None
        self._end_ns: Optional[int] = None
        self._pending_range: Optional[tuple[int, int]] = None
        self._pending_since: Optional[float] = None
        self._closed = False
        compression_type = _compression(compression)
        _prepare_directory(self.directory)
        try:
            self._file = open(self.mcap_path, 'xb')
        except OSError as err:
            raise BagError(f'{self.mcap_path}: cannot create: {err.strerror}') from None
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=compression_type)
        self._mcap.start(profile='ros2', library=library_identifier())
        self._file.flush()
        self._position = self._file.tell()
        self._write_metadata()

    # -- public API -------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        """Whether ``close()`` has finished the bag."""
        return self._closed

    @property
    def message_count(self) -> int:
        """Return the number of messages written so far (flushed or not)."""
        return sum(t.count + t.pending for t in self._topics.values())

    def topic_counts(self) -> dict[str, int]:
        """Return the messages written so far per topic (flushed or not)."""
        return {name: t.count + t.pending for name, t in self._topics.items()}

    def has_topic(self, name: str) -> bool:
        """Whether ``name`` was added."""
        return name in self._topics

    def add_topic(
        self, name: str, type_name: str, qos_yaml: str = '', type_hash: Optional[str] = None,
    ) -> None:
        """Add a topic: one MCAP channel (and its type's schema, once per type)."""
        with self._lock:
            self._check_open()
            known = self._topics.get(name)
            if known is not None:
                if known.type_name != type_name:
                    raise BagError(
                        f'{self.mcap_path}: topic {name} already added as {known.type_name}')
                return
            profiles = bag_qos.from_yaml(qos_yaml)  # bad YAML must not reach the file
            type_hash = bag_schema.type_description_hash(type_name) \
                if type_hash is None else type_hash
            channel_id = self._mcap.register_channel(
                topic=name, message_encoding='cdr', schema_id=self._schema_id(type_name),
                metadata={'offered_qos_profiles': qos_yaml, 'topic_type_hash': type_hash})
            self._topics[name] = _Topic(
                name, type_name, qos_yaml, type_hash, channel_id, profiles)
            self._after_write()

    def write(
        self, topic: str, data: bytes, log_time_ns: int,
        publish_time_ns: Optional[int] = None,
    ) -> None:
        """Append one CDR-serialized message received at ``log_time_ns``."""
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                raise BagError(f'{self.mcap_path}: topic {topic} was not added')
            log_time_ns = int(log_time_ns)
            self._mcap.add_message(
                channel_id=entry.channel_id, log_time=log_time_ns, data=bytes(data),
                publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
                sequence=(entry.count + entry.pending) & 0xFFFFFFFF)
            entry.pending += 1
            low, high = self._pending_range or (log_time_ns, log_time_ns)
            self._pending_range = (min(low, log_time_ns), max(high, log_time_ns))
            if self._pending_since is None:
                self._pending_since = self._monotonic()
            self._after_write()
            self.tick()

    def tick(self) -> None:
        """Flush the open chunk if it holds data older than ``flush_interval_s``."""
        with self._lock:
            if self._closed or self._pending_since is None or self._flush_interval_s is None:
                return
            if self._monotonic() - self._pending_since >= self._flush_interval_s:
                self.flush()

    def flush(self) -> None:
        """Finish the open chunk, hand it to the kernel and rewrite metadata.yaml."""
        with self._lock:
            self._check_open()
            self._mcap.flush()
            self._after_write()

    def close(self) -> None:
        """Write the last chunk, the summary (index, Statistics) and final metadata."""
        with self._lock:
            if self._closed:
                return
            self._mcap.flush()
            self._chunk_flushed()
            serialized = yamlio.dump(self._metadata()) + '\n'
            self._mcap.add_metadata('rosbag2', {'serialized_metadata': serialized})
            self._mcap.finish()
            self._file.close()
            self._closed = True
            self._write_metadata()

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'{self.mcap_path}: bag is closed')

    def _schema_id(self, type_name: str) -> int:
        if type_name not in self._schemas:
            definition = bag_schema.message_definition(type_name)
            self._schemas[type_name] = self._mcap.register_schema(
                name=type_name, encoding=definition.encoding,
                data=definition.text.encode('utf-8'))
        return self._schemas[type_name]

    def _after_write(self) -> None:
        # With chunking, the file only grows when the mcap writer finishes a chunk.
        if self._file.tell() != self._position:
            self._chunk_flushed()

    def _chunk_flushed(self) -> None:
        self._file.flush()
        self._position = self._file.tell()
        for entry in self._topics.values():
            entry.count += entry.pending
            entry.pending = 0
        if self._pending_range is not None:
            low, high = self._pending_range
            self._start_ns = low if self._start_ns is None else min(self._start_ns, low)
            self._end_ns = high if self._end_ns is None else max(self._end_ns, high)
        self._pending_range = None
        self._pending_since = None
        self._write_metadata()

    def _metadata(self) -> dict[str, Any]:
        start = self._start_ns or 0
        duration = 0 if self._end_ns is None else self._end_ns - start
        count = sum(t.count for t in self._topics.values())
        times = {'duration': {'nanoseconds': duration},
                 'starting_time': {'nanoseconds_since_epoch': start}}
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            **times,
            'message_count': count,
            'topics_with_message_count': [self._topic_info(t) for t in self._topics.values()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.mcap_path.name],
            'files': [{'path': self.mcap_path.name,
                       'starting_time': times['starting_time'],
                       'duration': times['duration'], 'message_count': count}],
            'custom_data': None,
            'ros_distro': ROS_DISTRO,
        }

    @staticmethod
    def _topic_info(entry: _Topic) -> dict[str, Any]:
        return {
            'topic_metadata': {
                'name': entry.name, 'type': entry.type_name, 'serialization_format': 'cdr',
                'offered_qos_profiles': entry.profiles,
                'type_description_hash': entry.type_hash,
            },
            'message_count': entry.count,
        }

    def _write_metadata(self) -> None:
        text = yamlio.dump({'rosbag2_bagfile_information': self._metadata()}) + '\n'
        path = self.directory / METADATA_FILE
        tmp = path.with_name(METADATA_FILE + '.tmp')
        try:
            tmp.write_text(text, encoding='utf-8')
            os.replace(tmp, path)
        except OSError as err:
            raise BagError(f'{path}: cannot write metadata: {err.strerror}') from None
