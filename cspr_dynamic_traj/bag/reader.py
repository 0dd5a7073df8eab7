"""
Read rosbag2 MCAP bags, including ones cut short by a crash.

``open_bag`` takes a bag directory or an ``.mcap`` file. A complete file is read
through its summary (chunk index, Statistics). A file without a usable summary,
such as one left by a recorder killed with SIGKILL, is read linearly instead, up to
its last complete record: every complete chunk comes back and the cut-off tail is
reported in ``Bag.problem``. Every problem that leaves nothing to read raises
``BagError`` with a one-line message naming the file.
"""

from dataclasses import dataclass, field
import heapq
import importlib
import io
import os
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple, Optional

from cspr_dynamic_traj.bag import yamlio
from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.errors import BagError

MCAP_MAGIC = b'\x89MCAP0\r\n'
_OP_HEADER = 0x01


class TopicInfo(NamedTuple):
    """One recorded topic: name, type, message count, offered QoS YAML, type hash."""

    name: str
    type: str  # noqa: A003 - the rosbag2 field name
    count: int
    qos_yaml: str
    type_hash: str


class BagMessage(NamedTuple):
    """One recorded message: topic, type name, CDR bytes, log (receive) time in ns."""

    topic: str
    type: str  # noqa: A003 - the rosbag2 field name
    data: bytes
    log_time_ns: int


@dataclass
class _Scan:
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    start_ns: Optional[int] = None
    end_ns: Optional[int] = None
    chunks: int = 0
    problem: str = ''


def _error(path: Path, problem: str) -> BagError:
    return BagError(f'{path}: {problem}')


def _first_line(err: BaseException) -> str:
    text = str(err).strip() or type(err).__name__
    return text.splitlines()[0]


def resolve_mcap_path(path: str | os.PathLike) -> Path:
    """Return the MCAP file of a bag directory or file path, or raise BagError."""
    path = Path(path)
    if not path.exists():
        raise _error(path, 'no such file or directory')
    if path.is_file():
        return path
    listed = _files_from_metadata(path)
    if listed:
        missing = [p for p in listed if not (path / p).is_file()]
        if missing:
            raise _error(path, f'bag file {missing[0]} listed in metadata.yaml is missing')
        if len(listed) > 1:
            raise _error(path, f'split bags ({len(listed)} files) are not supported')
        return path / listed[0]
    found = sorted(path.glob('*.mcap'))
    if not found:
        raise _error(path, 'no .mcap file in bag directory')
    if len(found) > 1:
        raise _error(path, f'{len(found)} .mcap files and no metadata.yaml listing them')
    return found[0]


def _files_from_metadata(directory: Path) -> list[str]:
    meta = directory / 'metadata.yaml'
    if not meta.is_file():
        return []
    try:
        info = yamlio.load(meta.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
        return [Path(p).name for p in info['relative_file_paths']]
    except Exception as err:  # a broken metadata.yaml should name itself, whatever broke
        raise _error(meta, f'unreadable metadata: {_first_line(err)}') from None


def _check_header(path: Path, stream: io.BufferedReader) -> None:
    head = stream.read(8)
    if not head:
        raise _error(path, 'empty file')
    if head != MCAP_MAGIC:
        if MCAP_MAGIC.startswith(head):
            raise _error(path, 'truncated header (file ends inside the MCAP magic)')
        raise _error(path, 'not an MCAP file (bad magic)')
    opcode = stream.read(1)
    length = stream.read(8)
    if len(opcode) < 1 or len(length) < 8:
        raise _error(path, 'truncated header (file ends inside the header record)')
    if opcode[0] != _OP_HEADER:
        raise _error(path, 'not an MCAP file (no header record after the magic)')
    size = int.from_bytes(length, 'little')
    # Compare with what is left first: a damaged length (up to 2^64) must not reach read().
    if size > os.fstat(stream.fileno()).st_size - stream.tell() or \
            len(stream.read(size)) < size:
        raise _error(path, 'truncated header (file ends inside the header record)')
    stream.seek(0)


class Bag:
    """An open bag: its topics, counts, time range and messages in log-time order."""

    def __init__(self, mcap_path: Path, directory: Optional[Path] = None) -> None:
        self.path = mcap_path
        self.directory = directory
        try:
            with open(mcap_path, 'rb') as stream:
                _check_header(mcap_path, stream)
                self._summary = self._read_summary(stream)
        except OSError as err:
            raise _error(mcap_path, f'cannot read: {err.strerror}') from None
        self._scan = self._index() if self._summary is not None else self._linear_scan()
        self.truncated = bool(self._scan.problem)
        self.problem = self._scan.problem

    # -- topics and counts --------------------------------------------------------------
    @property
    def indexed(self) -> bool:
        """Whether the file has a summary (index) and is read through it."""
        return self._summary is not None

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Return the recorded topics by name."""
        out = {}
        for channel in self._scan.channels.values():
            schema = self._scan.schemas.get(channel.schema_id)
            meta = channel.metadata or {}
            out[channel.topic] = TopicInfo(
                channel.topic, schema.name if schema else '', self._scan.counts.get(
                    channel.id, 0), meta.get('offered_qos_profiles', ''),
                meta.get('topic_type_hash', ''))
        return out

    @property
    def encodings(self) -> dict[str, str]:
        """Return the message encoding of every topic ('cdr' in a rosbag2 bag)."""
        return {c.topic: c.message_encoding for c in self._scan.channels.values()}

    @property
    def message_count(self) -> int:
        """Return the number of readable messages."""
        return sum(self._scan.counts.values())

    def schema_text(self, type_name: str) -> str:
        """Return the schema text stored for ``type_name`` ('' if none)."""
        for schema in self._scan.schemas.values():
            if schema.name == type_name:
                return schema.data.decode('utf-8')
        return ''

    # -- messages ----------------------------------------------------------------------
    def messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[BagMessage]:
        """Yield the messages of ``topics`` (default: all) in log-time order."""
        wanted = None if topics is None else set(topics)
        unknown = sorted((wanted or set()) - set(self.topics))
        if unknown:
            raise _error(self.path, f'topic {unknown[0]} is not in the bag (topics: '
                         f'{", ".join(sorted(self.topics)) or "none"})')
        if self.indexed:
            yield from self._indexed_messages(wanted)
        else:
            yield from self._linear_messages(wanted)

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def close(self) -> None:
        """Release the bag (each iteration opens and closes its own file handle)."""

    def __enter__(self) -> 'Bag':
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    # -- indexed reading ---------------------------------------------------------------
    @staticmethod
    def _read_summary(stream: io.BufferedReader):
        from mcap.reader import SeekingReader
        try:
            summary = SeekingReader(stream).get_summary()
        except Exception:  # no footer, cut summary, bad offsets: read the file linearly
            summary = None
        if summary is None or summary.statistics is None:
            return None
        return summary

    def _index(self) -> _Scan:
        stats = self._summary.statistics
        scan = _Scan(schemas=dict(self._summary.schemas), channels=dict(self._summary.channels),
                     counts=dict(stats.channel_message_counts), chunks=stats.chunk_count)
        if stats.message_count:
            scan.start_ns, scan.end_ns = stats.message_start_time, stats.message_end_time
        return scan

    def _indexed_messages(self, wanted: Optional[set]) -> Iterator[BagMessage]:
        from mcap.reader import SeekingReader
        topics = None if wanted is None else sorted(wanted)
        # A handle per iteration, so that several iterations can run side by side.
        with open(self.path, 'rb') as stream:
            try:
                reader = SeekingReader(stream)
                reader._summary = self._summary  # read once at open; saves a re-read
                for schema, channel, message in reader.iter_messages(
                        topics, log_time_order=True):
                    yield BagMessage(channel.topic, schema.name if schema else '',
                                     message.data, message.log_time)
            except Exception as err:  # mcap, zstd and lz4 raise their own error types
                raise _error(self.path, f'corrupt data: {_first_line(err)}') from None

    # -- linear reading (no summary) ---------------------------------------------------
    def _records(self, scan: _Scan) -> Iterator[Any]:
        """Yield top-level records, stopping cleanly where the file is cut short."""
        from mcap.records import Footer
        from mcap.stream_reader import StreamReader
        with open(self.path, 'rb') as stream:
            reader = StreamReader(stream, emit_chunks=True, validate_crcs=True)
            try:
                for record in reader.records:
                    yield record
                    if isinstance(record, Footer):
                        return
            except Exception as err:  # EndOfFile, CRC or length errors: the file ends here
                scan.problem = (f'cut short or corrupt at byte {stream.tell()} '
                                f'({type(err).__name__}): kept {scan.chunks} complete chunks')
            else:
                scan.problem = 'file ends without a footer'

    def _chunk_messages(self, chunk: Any, scan: _Scan) -> list:
        from mcap.records import Channel, Message, Schema
        from mcap.stream_reader import breakup_chunk
        messages = []
        for record in breakup_chunk(chunk, validate_crc=True):
            if isinstance(record, Schema):
                scan.schemas[record.id] = record
            elif isinstance(record, Channel):
                scan.channels[record.id] = record
            elif isinstance(record, Message):
                messages.append(record)
        return messages

    def _walk(self, scan: _Scan) -> Iterator[tuple[int, list]]:
        """Yield (watermark, messages) per complete chunk or unchunked message."""
        from mcap.records import Channel, Chunk, Message, Schema
        for record in self._records(scan):
            if isinstance(record, Chunk):
                try:
                    messages = self._chunk_messages(record, scan)
                except Exception as err:  # a damaged chunk ends what can be trusted
                    scan.problem = (f'corrupt chunk after {scan.chunks} chunks: '
                                    f'{_first_line(err)}')
                    return
                scan.chunks += 1
                yield record.message_start_time, messages
            elif isinstance(record, Schema):
                scan.schemas[record.id] = record
            elif isinstance(record, Channel):
                scan.channels[record.id] = record
            elif isinstance(record, Message):
                yield record.log_time, [record]

    def _linear_scan(self) -> _Scan:
        scan = _Scan()
        for _, messages in self._walk(scan):
            for message in messages:
                scan.counts[message.channel_id] = scan.counts.get(message.channel_id, 0) + 1
                low = message.log_time if scan.start_ns is None else scan.start_ns
                high = message.log_time if scan.end_ns is None else scan.end_ns
                scan.start_ns = min(low, message.log_time)
                scan.end_ns = max(high, message.log_time)
        return scan

    def _linear_messages(self, wanted: Optional[set]) -> Iterator[BagMessage]:
        # Chunks are sorted inside and merged across: a message is released once no later
        # chunk can hold an earlier one, i.e. when it is older than the next chunk's start.
        heap: list = []
        order = 0
        for watermark, messages in self._walk(_Scan()):
            while heap and heap[0][0] <= watermark:
                yield heapq.heappop(heap)[2]
            for message in messages:
                channel = self._scan.channels.get(message.channel_id)
                if channel is None or (wanted is not None and channel.topic not in wanted):
                    continue
                schema = self._scan.schemas.get(channel.schema_id)
                item = BagMessage(channel.topic, schema.name if schema else '',
                                  message.data, message.log_time)
                heapq.heappush(heap, (message.log_time, order, item))
                order += 1
        while heap:
            yield heapq.heappop(heap)[2]


def open_bag(path: str | os.PathLike) -> Bag:
    """Open a bag directory or ``.mcap`` file for reading (raises BagError)."""
    path = Path(path)
    mcap_path = resolve_mcap_path(path)
    return Bag(mcap_path, path if path.is_dir() else None)


def get_message_class(type_name: str) -> type:
    """Return the generated Python class of ``pkg/msg/Type`` (raises BagError)."""
    ensure_ament_prefix_path()
    try:
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        get_message = None
    try:
        if get_message is not None:
            return get_message(type_name)
        package, namespace, name = _split(type_name)
        return getattr(importlib.import_module(f'{package}.{namespace}'), name)
    except (AttributeError, ImportError, ValueError) as err:
        raise BagError(f'{type_name}: message type not available: {_first_line(err)}') \
            from None


def _split(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split('/')
    if len(parts) == 2:
        parts.insert(1, 'msg')
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'invalid type name {type_name!r}')
    return parts[0], parts[1], parts[2]


def deserialize(type_name: str, data: bytes) -> Any:
    """Deserialize CDR ``data`` into a ROS message of ``type_name`` (imports rclpy)."""
    from rclpy.serialization import deserialize_message
    return deserialize_message(data, get_message_class(type_name))
