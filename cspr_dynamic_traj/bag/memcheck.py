"""
Measure the recorder's memory over a long simulated run (no ROS needed).

``python -m cspr_dynamic_traj.bag.memcheck [--minutes 10] [--rate 1000] [OUT_DIR]``
pushes ``minutes * 60 * rate`` JointState messages (three cables, as the robot's
``/cspr/cable_setpoints``) through ``Recorder`` with simulated time, so chunk sizes
and the time-based flush behave as in a real run of that length, and prints the peak
traced Python heap, the resident set size before and after, and the bag size.
"""

import argparse
import resource
import struct
import sys
import tempfile
import time
import tracemalloc
from typing import Any, Optional

from cspr_dynamic_traj.bag import qos as bag_qos
from cspr_dynamic_traj.bag.recorder import Recorder
from cspr_dynamic_traj.wire import CABLE_NAMES, stamp_parts

TOPIC = '/cspr/cable_setpoints'
TYPE = 'sensor_msgs/msg/JointState'


def _cdr_string(text: str) -> bytes:
    raw = text.encode() + b'\x00'
    return struct.pack('<I', len(raw)) + raw


def _pad(buf: bytearray, align: int) -> None:
    # CDR aligns primitives to their size, counted from after the 4-byte encapsulation.
    buf.extend(b'\x00' * (-(len(buf) - 4) % align))


def joint_state_cdr(stamp_ns: int, values: tuple[float, float, float]) -> bytes:
    """Return a little-endian CDR sensor_msgs/JointState (three joints), built by hand."""
    buf = bytearray(b'\x00\x01\x00\x00')
    sec, nsec = stamp_parts(stamp_ns)
    buf += struct.pack('<iI', sec, nsec) + _cdr_string('world')
    _pad(buf, 4)
    buf += struct.pack('<I', len(CABLE_NAMES))
    for name in CABLE_NAMES:
        _pad(buf, 4)
        buf += _cdr_string(name)
    for array in (values, (0.0, 0.0, 0.0), ()):
        _pad(buf, 4)
        buf += struct.pack('<I', len(array))
        if array:
            _pad(buf, 8)
            buf += struct.pack(f'<{len(array)}d', *array)
    return bytes(buf)


class _SimClock:
    """Simulated time shared by the log stamps and the writer's flush timer."""

    def __init__(self, start_ns: int) -> None:
        self.ns = start_ns

    def monotonic(self) -> float:
        return self.ns / 1e9


def _rss_kib() -> int:
    with open('/proc/self/status', encoding='ascii') as status:
        for line in status:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def simulate_run(out_dir: str, minutes: float = 10.0, rate_hz: float = 1000.0,
                 sample_every: int = 60_000) -> dict[str, Any]:
    """Record a simulated run into ``out_dir``; return memory and size figures."""
    count = int(minutes * 60 * rate_hz)
    period_ns = int(1e9 / rate_hz)
    clock = _SimClock(1_700_000_000_000_000_000)
    tracemalloc.start()
    rss_start = _rss_kib()
    samples = []
    started = time.perf_counter()
    with Recorder(out_dir, monotonic=clock.monotonic) as recorder:
        recorder.add_topic(TOPIC, TYPE, bag_qos.to_yaml([bag_qos.make_profile()]))
        for i in range(count):
            clock.ns += period_ns
            phase = i * 1e-3
            recorder.record(TOPIC, joint_state_cdr(clock.ns, (phase, 2 * phase, 3 * phase)),
                            clock.ns)
            if i % sample_every == 0:
                samples.append((i, tracemalloc.get_traced_memory()[0], _rss_kib()))
        bag_bytes = recorder.writer.mcap_path
    elapsed = time.perf_counter() - started
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {
        'messages': count, 'seconds': elapsed, 'traced_peak_bytes': peak,
        'rss_start_kib': rss_start, 'rss_end_kib': _rss_kib(), 'samples': samples,
        'bag_bytes': bag_bytes.stat().st_size,
    }


def main(argv: Optional[list[str]] = None) -> int:
    """Print the memory figures of a simulated run."""
    parser = argparse.ArgumentParser(prog='memcheck', description=__doc__.strip().splitlines()[0])
    parser.add_argument('out_dir', nargs='?', help='bag directory (default: a temp dir)')
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--rate', type=float, default=1000.0)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        result = simulate_run(args.out_dir or f'{tmp}/bag', args.minutes, args.rate)
    for i, traced, rss in result['samples']:
        print(f'after {i:>8} messages: traced heap {traced / 1024:8.0f} KiB, '
              f'RSS {rss:8d} KiB')
    print(f"{result['messages']} messages in {result['seconds']:.1f} s; traced peak "
          f"{result['traced_peak_bytes'] / 2**20:.2f} MiB; RSS {result['rss_start_kib']} -> "
          f"{result['rss_end_kib']} KiB; bag {result['bag_bytes'] / 2**20:.1f} MiB")
    return 0


if __name__ == '__main__':
    sys.exit(main())
