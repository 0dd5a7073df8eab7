"""
Rewrite a bag (typically one cut short by a crash) into a complete, indexed bag.

``python -m cspr_dynamic_traj.bag.repair SRC DST`` reads every message that ``open_bag``
can recover from SRC and writes them, with the recorded types, QoS offers and type
hashes, to the new bag directory DST, which then has a summary and a Statistics record
that tools needing the footer (``rosbags``, anything seeking) require.
"""

import os
import sys
from typing import Optional

from cspr_dynamic_traj.bag.errors import BagError
from cspr_dynamic_traj.bag.reader import open_bag
from cspr_dynamic_traj.bag.writer import BagWriter


def repair_bag(source: str | os.PathLike, destination: str | os.PathLike) -> int:
    """Copy every readable message of ``source`` into a new bag; return how many."""
    count = 0
    with open_bag(source) as bag, BagWriter(destination) as writer:
        for info in bag.topics.values():
            writer.add_topic(info.name, info.type, info.qos_yaml, info.type_hash)
        for message in bag.messages():
            writer.write(message.topic, message.data, message.log_time_ns)
            count += 1
    return count


def main(argv: Optional[list[str]] = None) -> int:
    """Run ``repair SRC DST``; exit status 2 with a one-line error on failure."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print('usage: repair SRC DST', file=sys.stderr)
        return 2
    try:
        count = repair_bag(args[0], args[1])
    except BagError as err:
        print(f'repair: error: {err}', file=sys.stderr)
        return 2
    print(f'repair: wrote {count} messages to {args[1]}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
