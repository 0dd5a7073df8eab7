"""Timing of calls in this process: medians over repetitions, garbage collection off."""

import gc
import itertools
import time
from typing import Any, Callable, List, NamedTuple

import numpy as np


class Timing(NamedTuple):
    """Seconds per call, one entry per repetition: wall clock, and this process's CPU time."""

    wall: List[float]
    cpu: List[float]

    def median(self, scale: float = 1.0) -> float:
        """Median wall time per call, times scale (1e6 for microseconds)."""
        return scale * float(np.median(self.wall))

    def median_cpu(self, scale: float = 1.0) -> float:
        """Median CPU time per call, times scale: close to wall time unless descheduled."""
        return scale * float(np.median(self.cpu))


def time_calls(func: Callable, args: tuple, number: int, repeat: int) -> Timing:
    """Time func(*args): `repeat` samples, each the mean of `number` calls, gc off."""
    func(*args)
    enabled = gc.isenabled()
    gc.disable()
    try:
        wall, cpu = [], []
        for _ in range(repeat):
            loop = itertools.repeat(None, number)
            cpu0, start = time.process_time(), time.perf_counter()
            for _ in loop:
                func(*args)
            wall.append((time.perf_counter() - start) / number)
            cpu.append((time.process_time() - cpu0) / number)
        return Timing(wall, cpu)
    finally:
        if enabled:
            gc.enable()


def spread(values: Any) -> dict:
    """Min, median and max of a sequence."""
    values = np.asarray(values, dtype=float)
    return {'min': float(values.min()), 'median': float(np.median(values)),
            'max': float(values.max()), 'count': int(values.size)}
