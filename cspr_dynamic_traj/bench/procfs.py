"""
CPU counters of processes and of the machine, read from Linux ``/proc``.

``/proc/<pid>/stat`` gives a process's CPU time (all threads) and each thread's scheduling
policy; ``/proc/stat`` gives the machine's busy and total CPU time and the threads runnable
now. Every reader returns nan (or None, or an empty list) where ``/proc`` is missing.
"""

import math
import os
from typing import List, Optional, Tuple

SCHED_FIFO = 1


def clock_ticks() -> float:
    """Return the kernel's clock ticks per second (the unit of /proc/<pid>/stat times)."""
    return float(os.sysconf('SC_CLK_TCK')) if hasattr(os, 'sysconf') else 100.0


def _stat_fields(path: str) -> List[str]:
    """Fields of a /proc/.../stat line after the command name; [0] is field 3 (state)."""
    with open(path, encoding='ascii', errors='replace') as stream:
        data = stream.read()
    return data[data.rindex(')') + 2:].split()


def process_cpu_s(pid: int) -> float:
    """Return utime + stime of a process, all threads, in seconds (nan once it is gone)."""
    try:
        fields = _stat_fields(f'/proc/{pid}/stat')
    except (OSError, ValueError):
        return math.nan
    return (int(fields[11]) + int(fields[12])) / clock_ticks()


def runnable_threads() -> float:
    """Return how many threads are runnable on the machine now (procs_running), or nan."""
    try:
        with open('/proc/stat', encoding='ascii') as stream:
            for line in stream:
                if line.startswith('procs_running '):
                    return float(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return math.nan


def fifo_threads(pid: int) -> List[int]:
    """Return the SCHED_FIFO priorities of a process's threads (empty: none is real-time)."""
    out = []
    try:
        tasks = os.listdir(f'/proc/{pid}/task')
    except OSError:
        return out
    for task in tasks:
        try:
            fields = _stat_fields(f'/proc/{pid}/task/{task}/stat')
        except (OSError, ValueError):
            continue
        if len(fields) > 38 and int(fields[38]) == SCHED_FIFO:
            out.append(int(fields[37]))
    return out


def machine_ticks() -> Optional[Tuple[float, float]]:
    """Busy and total CPU seconds of the whole machine so far (Linux /proc/stat), or None."""
    try:
        with open('/proc/stat', encoding='ascii') as stream:
            fields = [float(x) for x in stream.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    hz = os.sysconf('SC_CLK_TCK') if hasattr(os, 'sysconf') else 100
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)
    return (sum(fields) - idle) / hz, sum(fields) / hz


def others_busy(before: Optional[tuple], own_cpu: float) -> Optional[float]:
    """Mean number of CPUs that other processes kept busy since `before`, or None."""
    after = machine_ticks()
    if before is None or after is None or after[1] <= before[1]:
        return None
    cpus = os.cpu_count() or 1
    return max(0.0, (after[0] - before[0] - own_cpu) / (after[1] - before[1]) * cpus)
