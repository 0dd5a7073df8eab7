"""
How a bench section runs: its effort, its printing, its targets, the report around it.

A section function takes a ``Context`` and returns a JSON-ready dict of its figures; it
prints its lines with ``ctx.say`` (silent under ``--json``), records each target with
``ctx.target`` (which returns ``'PASS'`` or ``'FAIL'`` to print next to the figure) and reads
its effort from ``ctx.quick`` and ``ctx.effort``. A section that cannot run here raises
``SectionSkipped`` with the reason. ``run_sections`` runs a list of them in order and prints
the text report or one JSON object; its exit code is 0 when every recorded target passes,
1 otherwise.
"""

import argparse
import json
import math
import os
import platform
import sys
import time
from typing import Any, Callable, Dict, List, NamedTuple, Sequence, Tuple

import numpy as np

from .procfs import machine_ticks, others_busy

SEED = 2018


class Effort(NamedTuple):
    """Repetition counts of one run (full or --quick)."""

    check_repeat: int
    check_number: int
    random_cases: int
    random_repeat: int
    random_number: int
    batch_repeat: int
    chunk_sweep: Tuple[int, ...]
    brute_repeat: int
    brute_number: int
    brute_cases: int
    transition_cases: int
    plan_repeat: int
    bound_number: int


FULL = Effort(check_repeat=9, check_number=2000, random_cases=300, random_repeat=5,
              random_number=100, batch_repeat=5, chunk_sweep=(4096, 65536, 262144),
              brute_repeat=9, brute_number=100, brute_cases=100, transition_cases=20,
              plan_repeat=21, bound_number=200)
QUICK = Effort(check_repeat=5, check_number=500, random_cases=40, random_repeat=3,
               random_number=20, batch_repeat=2, chunk_sweep=(), brute_repeat=5,
               brute_number=20, brute_cases=10, transition_cases=5, plan_repeat=3,
               bound_number=20)


class SectionSkipped(Exception):
    """A section whose prerequisites are missing on this machine; the message says which."""


class Context:
    """What a section gets: effort, a seeded generator, printing and target recording."""

    def __init__(self, quick: bool, text: bool, seed: int = SEED) -> None:
        self.quick = quick
        self.effort = QUICK if quick else FULL
        self.text = text
        self.seed = seed
        self.section = ''
        self.targets: List[dict] = []

    def rng(self, stream: int = 0) -> np.random.Generator:
        """Return a generator of its own for each use, so sections do not share streams."""
        return np.random.default_rng([self.seed, stream])

    def say(self, line: str = '') -> None:
        """Print one line of the text report (nothing under --json)."""
        if self.text:
            print(line, flush=True)

    def target(self, name: str, value: float, op: str, limit: float, unit: str) -> str:
        """Record a target of the current section; return PASS or FAIL."""
        passed = bool(value <= limit if op == '<=' else value >= limit)
        self.targets.append({'section': self.section, 'name': name, 'value': value,
                             'op': op, 'limit': limit, 'unit': unit, 'pass': passed})
        return 'PASS' if passed else 'FAIL'


def environment() -> dict:
    """Where the figures were measured."""
    load = os.getloadavg() if hasattr(os, 'getloadavg') else None
    return {'python': platform.python_version(), 'numpy': np.__version__,
            'machine': platform.machine(), 'system': platform.system(),
            'cpus': os.cpu_count(), 'loadavg_start': list(load) if load else None}


def finite_json(value: Any) -> Any:
    """Replace non-finite floats by None, recursively, so the output is strict JSON."""
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


Section = Callable[[Context], dict]


def run_sections(order: Sequence[Tuple[str, Section]], args: argparse.Namespace) -> int:
    """Run the sections in order; print the text report or one JSON object; 1 on a FAIL."""
    quick = bool(getattr(args, 'quick', False))
    as_json = bool(getattr(args, 'json', False))
    ctx = Context(quick, text=not as_json)
    command = 'cspr-traj bench' + (' --quick' if quick else '') + (' --json' if as_json else '')
    env = environment()
    ctx.say(f'{command}: python {env["python"]}, numpy {env["numpy"]}, {env["cpus"]} cpus, '
            f'load {env["loadavg_start"]}; medians of this run')
    began, cpu0, ticks = time.perf_counter(), time.process_time(), machine_ticks()
    sections: Dict[str, Any] = {}
    for name, func in order:
        ctx.section = name
        ctx.say()
        try:
            sections[name] = func(ctx)
        except SectionSkipped as why:
            sections[name] = {'skipped': str(why)}
            ctx.say(f'{name}: skipped: {why}')
    failed = [t for t in ctx.targets if not t['pass']]
    elapsed = time.perf_counter() - began
    env['others_busy_cpus'] = others_busy(ticks, time.process_time() - cpu0)
    busy = env['others_busy_cpus']
    ctx.say()
    ctx.say(f'{len(ctx.targets) - len(failed)}/{len(ctx.targets)} targets pass'
            + (': FAIL ' + ', '.join(t['name'] for t in failed) if failed else '')
            + f' ({elapsed:.1f} s; other processes kept '
            + ('?' if busy is None else f'{busy:.2f}') + f' of {env["cpus"]} cpus busy)')
    if as_json:
        report = {'command': command, 'quick': quick, 'environment': env, 'seed': ctx.seed,
                  'elapsed_s': elapsed, 'sections': sections, 'targets': ctx.targets,
                  'all_pass': not failed}
        print(json.dumps(finite_json(report), indent=1, allow_nan=False))
    sys.stdout.flush()
    return 1 if failed else 0
