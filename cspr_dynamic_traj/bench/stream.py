"""
The ``stream`` bench section: 1000 Hz setpoints between two node processes; lockstep RTF.

The runs themselves are in ``stream_nodes`` (two processes watched from outside) and
``lockstep`` (the simulator fed in this process); this module prints their figures, records
their targets, and measures the machine's own floor for the on-time target (a bare 1 kHz
sleep loop).
"""

import json
import os
import subprocess
import sys

import numpy as np

from . import lockstep
from . import stream_nodes
from .common import ELLIPSE, new_domain_id, RATE, require_ros, restore_terminate
from .common import terminate_as_interrupt
from .harness import Context

# Targets of the stream section, on this 2-core machine.
STREAM_ON_TIME_TARGET = 99.9  # % of periods published within 0.5 ms of their time
STREAM_P99_TARGET_MS = 1.0  # stamp to receipt in the simulator
STREAM_CPU_TARGET = 30.0  # generator, % of one core
LOCKSTEP_RTF_TARGET = 5.0  # simulated s / wall s
STREAM_PRIORITY = 50  # the second line: SCHED_FIFO priority of the generator's stream thread


def run(ctx: Context) -> dict:
    """Stream at 1000 Hz between two node processes; the lockstep real-time factor."""
    params = require_ros('diagnostic_msgs.msg', 'sensor_msgs.msg')
    window = 5.0 if ctx.quick else 30.0
    moving = (True,) if ctx.quick else (False, True)
    root = hasattr(os, 'geteuid') and os.geteuid() == 0
    ctx.say(f'stream: trajectory_generator and winch_simulator (wall clock) as two processes '
            f'at {RATE:g} Hz, lab robot, {window:g} s per run, each on a DDS domain of its '
            f'own (localhost); generator on the lab ellipse (start, omega '
            f'{ELLIPSE["omega"]} rad/s) or at rest')
    how = 'as root, so it can apply' if root else 'without root: it may fall back'
    ctx.say(f'  stream_priority {STREAM_PRIORITY} = SCHED_FIFO for the stream thread: this '
            f'bench runs {how}')
    ctx.say(f'  {"run":22s} {"on time":>8s} {"periods":>7s} {"pub.":>6s} {"worst*":>8s}   '
            f'{"latency p50 / p99*":>20s}   {"CPU gen":>7s}   {"sim":>6s} {"others":>6s} '
            f'{"runnable":>8s}')
    saved = terminate_as_interrupt()
    runs = []
    try:
        for priority in (0, STREAM_PRIORITY):
            for move in moving:
                one = stream_nodes.stream_run(params, priority, move, window, new_domain_id())
                runs.append(one)
                _say_stream_run(ctx, one)
        ctx.say('  * worst lateness: since the generator started (its stats are cumulative); '
                'latency: since the simulator started (start-up and ~1 s of settling '
                'included). The rest is over the window: differences of the diagnostics '
                'that open and close it, CPU from /proc/<pid>/stat as % of one core, others '
                '= CPUs kept busy by other processes (/proc/stat), runnable = threads '
                'runnable on the machine (median/max of ~3 samples a second; above the CPU '
                'count, threads wait for a CPU)')
        floor = _bench_floor(ctx, window)
        rtf = _bench_lockstep(ctx, params)
    finally:
        restore_terminate(saved)
    return {'rate_hz': RATE, 'window_s': window, 'ellipse': ELLIPSE, 'root': root,
            'runs': runs, 'sleep_loop_floor': floor, 'lockstep': rtf}


def _bench_floor(ctx: Context, window: float) -> list:
    """Measure the machine's own floor for the on-time target: a bare 1 kHz sleep loop."""
    seconds = min(window, 10.0)
    floor = [sleep_loop_floor(priority, seconds) for priority in (0, STREAM_PRIORITY)]
    each = ', '.join(f'priority {f["priority"]}: {f["on_time_percent"]:.3f} % on time, worst '
                     f'{f["worst_ms"]:.1f} ms' for f in floor)
    ctx.say(f'stream: floor of this machine, a bare Python loop sleeping to a 1 ms grid for '
            f'{seconds:g} s (no ROS, no DDS; information): {each}')
    return floor


def _say_stream_run(ctx: Context, run: dict) -> None:
    where = 'moving' if run['moving'] else 'rest'
    fifo = ' FIFO' if run['stream_thread_fifo'] else ''
    label = f'{where}, priority {run["priority"]}{fifo}'
    tag = f'{where}_prio{run["priority"]}'
    cpu = run['cpu_percent']
    on_time = ctx.target(f'stream_on_time_percent_{tag}', run['on_time_percent'], '>=',
                         STREAM_ON_TIME_TARGET, '%')
    p99 = ctx.target(f'stream_latency_p99_ms_{tag}', run['latency_p99_ms'], '<=',
                     STREAM_P99_TARGET_MS, 'ms')
    gen = ctx.target(f'stream_generator_cpu_percent_{tag}', cpu['generator'], '<=',
                     STREAM_CPU_TARGET, '%')
    ctx.say(f'  {label:22s} {run["on_time_percent"]:7.3f}% {run["periods"]:7d} '
            f'{run["published_percent"]:5.1f}% {run["worst_lateness_ms_since_start"]:6.1f} ms'
            f'   {run["latency_p50_ms"]:6.2f} / {run["latency_p99_ms"]:6.2f} ms   '
            f'{cpu["generator"]:5.1f} %   {cpu["simulator"]:5.1f} % '
            f'{run["others_busy_cpus"]:6.2f} {run["runnable_median"]:4.0f}/'
            f'{run["runnable_max"]:.0f}')
    ctx.say(f'    on time >= {STREAM_ON_TIME_TARGET:g} % {on_time}, p99 <= '
            f'{STREAM_P99_TARGET_MS:g} ms {p99}, generator <= {STREAM_CPU_TARGET:g} % {gen}')
    sim = run['simulator']
    notes = [f'skipped ahead {run["skipped_ahead"]}', f'watchdog trips {sim["watchdog_trips"]}',
             f'slack events {sim["slack_events"]}', f'bad setpoints {sim["bad_setpoints"]}',
             f'max tracking error {1e3 * sim["max_tracking_error_m"]:.2f} mm',
             f'start-up {run["startup_s"]:.1f} s',
             f'load average {run["loadavg_1min_end"]:.2f} at the end']
    if run['priority'] and not run['stream_thread_fifo']:
        notes.append('SCHED_FIFO NOT applied' + (' (see the warning in its log)'
                                                 if run['priority_warning'] else ''))
    if run['stream_endpoints'] != [1, 1]:
        notes.append(f'WARNING: {run["stream_endpoints"][0]} publishers, '
                     f'{run["stream_endpoints"][1]} subscribers on cable_setpoints (another '
                     'run on this domain?)')
    ctx.say('    ' + ', '.join(notes))


def _bench_lockstep(ctx: Context, params: str) -> dict:
    """Lockstep simulator fed in this process at the 1000 Hz stamp spacing: RTF."""
    seconds, repeat = (1.0, 1) if ctx.quick else (5.0, 3)
    setpoints = lockstep.lockstep_setpoints(seconds)
    # The target is for the executor the winch_simulator process spins (ros/spin.py).
    kind = lockstep.node_executor_kind()
    runs = [lockstep.lockstep_rtf(params, setpoints, kind, new_domain_id())
            for _ in range(repeat)]
    other = 'single' if kind == 'events' else None
    single = lockstep.lockstep_rtf(params, setpoints, other, new_domain_id()) if other \
        else None
    rtf = float(np.median([r['rtf'] for r in runs]))
    per_cpu = float(np.median([r['rtf_per_cpu_s'] for r in runs]))
    physics = float(np.median([r['physics_rtf'] for r in runs]))
    each = ', '.join(f'{r["rtf"]:.2f}' for r in runs)
    verdict = ctx.target('lockstep_rtf', rtf, '>=', LOCKSTEP_RTF_TARGET, 'x')
    name = {'events': 'EventsExecutor', 'single': 'SingleThreadedExecutor'}
    ctx.say(f'stream: lockstep winch_simulator (control_rate {RATE:g}), {len(setpoints)} '
            f'setpoints of the lab ellipse from rest (CDR bytes) fed in-process as fast as it '
            f'takes them ({repeat} x {seconds:g} s simulated)')
    ctx.say(f'  real-time factor, {name[kind]} (as the node spins)  median {rtf:5.2f} x   '
            f'(runs {each}; per CPU second of this process {per_cpu:.2f}; inside '
            f'WinchSimulator alone {physics:.2f})   target >= {LOCKSTEP_RTF_TARGET:g} x  '
            f'{verdict}')
    if single is not None:
        ctx.say(f'  real-time factor, SingleThreadedExecutor (information)  '
                f'{single["rtf"]:5.2f} x   (per CPU second {single["rtf_per_cpu_s"]:.2f}; '
                f'physics alone {single["physics_rtf"]:.2f})')
    return {'seconds': seconds, 'setpoints': len(setpoints), 'executor': kind, 'runs': runs,
            'rtf_median': rtf, 'rtf_per_cpu_s_median': per_cpu, 'physics_rtf_median': physics,
            'single': single}


SLEEP_LOOP = r"""
import json, os, sys, time
priority, seconds, period = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
if priority > 0:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, PermissionError, OSError):
        priority = 0
count = int(seconds * 1e9 / period)
t0, late, worst = time.monotonic_ns(), 0, 0
for k in range(1, count + 1):
    target = t0 + k * period
    delay = target - time.monotonic_ns()
    if delay > 0:
        time.sleep(delay * 1e-9)
    lateness = time.monotonic_ns() - target
    late += lateness > 500_000
    worst = max(worst, lateness)
print(json.dumps({'priority': priority, 'periods': count,
                  'on_time_percent': 100.0 * (count - late) / count,
                  'worst_ms': worst * 1e-6}))
"""


def sleep_loop_floor(priority: int, seconds: float) -> dict:
    """
    Return how a bare 1 kHz sleep loop keeps time here: % of periods within 0.5 ms, worst.

    A process that does nothing but sleep to an absolute 1 ms grid, with no ROS, no DDS and
    no GIL contention: the machine's own floor for the on-time target.
    """
    period = int(round(1e9 / RATE))
    out = subprocess.run([sys.executable, '-c', SLEEP_LOOP, str(int(priority)), str(seconds),
                          str(period)], capture_output=True, text=True, check=True,
                         timeout=seconds + 30.0)
    return json.loads(out.stdout)
