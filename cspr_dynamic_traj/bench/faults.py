"""
The ``faults`` bench section: the stream while the generator stalls.

The generator streams the lab ellipse (omega 2.0 rad/s, outside the static workspace on its
-x side) at a 1 kHz control grid to a wall-clock winch simulator. Once the generator holds
PERIODIC, a window of 60 s of wall clock (``--quick``: 12 s) opens, and the generator is
SIGSTOPped for 0.3 s every 3 s, as a collector pause, swapping or a starved CPU would. The
run is made twice, one after the other (two 1 kHz simulators at once starved each other on
this 2-core machine): the simulator following ``cable_trajectory`` (the fail-safe path),
then ``cable_setpoints`` (printed beside it). Both topics are on in both runs: this process
takes the one the simulator does not follow, raw, and counts it. It watches /diagnostics
only (``FaultWatch`` without the robot's 1 kHz outputs) and reads CPU times from /proc.

Figures of each run (counters as differences of the simulator's diagnostics that open and
close the window): starved follower periods (a control period past the end of the
trajectory in force while the robot moved), slack events, the largest tracking error and
the smallest tension (the simulator's own extremes since it started: the ramp-up is in
them), watchdog trips, bad commands, stream lapses, the simulator's largest lag behind the
clock (its own stalls, apart from the generator's), the generator's CPU per second it ran
(paused time left out) as % of a core. Then, in this process (``bench.trajectory.costs``):
what one stop tail costs to plan (``stop_segments``) and to look up
(``Generator.stop_tail``), and one message to build, serialise and publish. Targets on this
2-core machine, on the trajectory path: starved periods 0, slack events 0, tracking error
<= 1 mm, generator <= 30 % of a core.
"""

import math
import os
import sys
import tempfile
import threading
import time
from typing import Dict, List, Optional

from .common import domain_id, ELLIPSE, number, RATE, require_ros, restore_terminate
from .common import terminate_as_interrupt
from .harness import Context
from .procfs import process_cpu_s

NS = 1_000_000_000
OMEGA = 2.0
WINDOW_S, QUICK_WINDOW_S = 60.0, 12.0
PAUSE_S, EVERY_S = 0.3, 3.0
TRACKING_TARGET_M = 1e-3
CPU_TARGET_PERCENT = 30.0
STARTUP_S = 90.0
PATHS = ('cable_trajectory', 'cable_setpoints')
SIMULATOR = '/cspr/winch_simulator: simulated cable drive'


def lab_ellipse() -> dict:
    """Return the lab ellipse at the faults' frequency (config/lab_check.yaml, 2.0 rad/s)."""
    return {**ELLIPSE, 'omega': OMEGA}


def _commands(params: str, path: str) -> Dict[str, List[str]]:
    """Return the generator's and the simulator's commands at RATE, both at the centre."""
    from ..processes import node_command
    rest = ', '.join(f'{x:.1f}' for x in lab_ellipse()['center'])
    rate = ('-p', f'control_rate:={RATE}')
    return {'generator': node_command('trajectory_generator', params, *rate,
                                      '-p', f'rest_position:=[{rest}]'),
            'simulator': node_command('winch_simulator', params, *rate,
                                      '-p', f'initial_position:=[{rest}]',
                                      '-p', f'command_topic:={path}')}


def _values(watch, name: str) -> Dict[str, str]:
    """Return the last diagnostics key-values of status ``name`` (empty before any)."""
    seen = watch.by_name.get(name)
    return dict(seen[-1].values) if seen else {}


def _fresh(watch, since_ns: int) -> bool:
    """Return whether the simulator and the generator both reported since ``since_ns``."""
    streams = [watch.by_name.get(SIMULATOR), watch.gen]
    return all(s and s[-1].stamp_ns > since_ns for s in streams)


def fault_run(params: str, path: str, window_s: float, domain_id: int, log_dir: str) -> dict:
    """Run the window on one path, the generator paused PAUSE_S every EVERY_S; its figures."""
    from ..fault_watch import FaultWatch
    from ..processes import environment, Processes
    from ..requests import robot_from_file
    env = environment(domain_id)
    other = [p for p in PATHS if p != path]
    with Processes(os.path.join(log_dir, path)) as procs:
        for name, command in _commands(params, path).items():
            procs.start(name, command, env)
        # The topic the simulator does not follow is taken too: both topics on.
        watch = FaultWatch(domain_id, robot_from_file(params), robot_outputs=False,
                           trajectories=False, counted=other)
        try:
            watch.until(lambda: watch.client.wait_ready(0.05)[0], STARTUP_S,
                        'generator ready', procs.check_alive)
            ok, message = watch.client.request('start', 60.0, **lab_ellipse())
            if not ok:
                raise RuntimeError(f'the generator refused start: {message.splitlines()[0]}')
            watch.until(lambda: watch.phase() == 'PERIODIC', 60.0, 'PERIODIC',
                        procs.check_alive)
            mark = time.time_ns()
            watch.until(lambda: _fresh(watch, mark), 10.0, 'diagnostics', procs.check_alive)
            before = _values(watch, SIMULATOR)
            lapses0 = int(watch.stream().get('lapses', 0))
            counted0 = dict(watch.counts)
            window = _paused_window(watch, procs, window_s)
            after_ns = time.time_ns()
            watch.until(lambda: _fresh(watch, after_ns), 10.0, 'diagnostics', procs.check_alive)
            out = {'path': path, **window,
                   'lapses': int(watch.stream().get('lapses', 0)) - lapses0,
                   'other_topic_rate_hz': {t: (watch.counts[t] - counted0[t]) / window['wall_s']
                                           for t in other},
                   'loadavg_end': os.getloadavg()[0],
                   **_path_figures(before, _values(watch, SIMULATOR))}
            return out
        finally:
            watch.close()


def _pause(gen, watch) -> float:
    """SIGSTOP the generator for PAUSE_S while the watch spins; return the pause [s]."""
    # SIGCONT from a timer thread: the watch's spin may overrun PAUSE_S by a callback's
    # length on a loaded machine, and the pause must be the one the section says it makes.
    resumed: Dict[str, int] = {}

    def resume() -> None:
        resumed['ns'] = gen.resume()

    stopped_ns = gen.suspend()
    timer = threading.Timer(PAUSE_S, resume)
    timer.start()
    try:
        watch.for_seconds(PAUSE_S)
    finally:
        timer.join()
        if 'ns' not in resumed:  # the timer never ran (interpreter shutting down)
            resume()
    return (resumed['ns'] - stopped_ns) / 1e9


def _paused_window(watch, procs, window_s: float) -> dict:
    """SIGSTOP the generator PAUSE_S every EVERY_S for window_s; CPU and pause times."""
    gen, sim = procs['generator'], procs['simulator']
    load0 = os.getloadavg()[0]
    cpu0, sim0, start = process_cpu_s(gen.pid), process_cpu_s(sim.pid), time.monotonic()
    paused_s, pauses = 0.0, 0
    while start + (pauses + 1) * EVERY_S + PAUSE_S <= start + window_s:
        due = start + (pauses + 1) * EVERY_S
        watch.for_seconds(max(due - time.monotonic(), 0.0), procs.check_alive)
        paused_s += _pause(gen, watch)
        pauses += 1
    watch.for_seconds(max(start + window_s - time.monotonic(), 0.0), procs.check_alive)
    cpu, wall = process_cpu_s(gen.pid) - cpu0, time.monotonic() - start
    return {'wall_s': wall, 'pauses': pauses, 'paused_s': paused_s, 'loadavg_start': load0,
            'generator_cpu_percent': 100.0 * cpu / (wall - paused_s),
            'generator_cpu_wall_percent': 100.0 * cpu / wall,
            'simulator_cpu_percent': 100.0 * (process_cpu_s(sim.pid) - sim0) / wall}


def _path_figures(before: Dict[str, str], after: Dict[str, str]) -> dict:
    """Return the simulator's figures: counters over the window, maxima since its start."""
    def delta(key: str) -> float:
        return number(after, key) - number(before, key)
    return {'starved_periods': delta('starved periods'), 'slack_events': delta('slack events'),
            'watchdog_trips': delta('watchdog trips'), 'clock_jumps': delta('clock jumps'),
            'bad_commands': delta('bad commands'),
            'bad_command_kinds': after.get('bad commands by kind', ''),
            'max_tracking_error_m': number(after, 'max tracking error [m]'),
            'min_tension_n': number(after, 'min tension [N]'),
            'max_physics_lag_s': number(after, 'max physics lag [s]'),
            'latency_p99_ms': number(after, 'latency_p99_ms')}


def run(ctx: Context) -> dict:
    """Run the ``faults`` section: both paths under a generator paused every 3 s."""
    params = require_ros()
    from .trajectory import costs
    window = QUICK_WINDOW_S if ctx.quick else WINDOW_S
    ctx.say(f'faults: the generator SIGSTOPped {PAUSE_S:g} s every {EVERY_S:g} s for '
            f'{window:g} s of wall clock, lab ellipse at {OMEGA:g} rad/s, {RATE:g} Hz grid, '
            'a wall-clock simulator on each path in turn, each run on a DDS domain of its '
            'own (localhost)')
    saved = terminate_as_interrupt()
    try:
        with tempfile.TemporaryDirectory(prefix='cspr_bench_faults_') as log_dir:
            runs = {path: fault_run(params, path, window, domain_id(), log_dir)
                    for path in PATHS}
        figures = {'window_s': window, 'pause_s': PAUSE_S, 'every_s': EVERY_S,
                   'rate_hz': RATE, 'omega': OMEGA, 'runs': runs,
                   'costs': costs(params, repeats=20 if ctx.quick else 100,
                                  domain_id=domain_id())}
    finally:
        restore_terminate(saved)
    _say(ctx, figures)
    return figures


def _say(ctx, f: dict) -> None:
    """Print the section's lines and record its targets."""
    ctx.say(f'  {"path":17s} {"pauses":>6s} {"lapses":>6s} {"starved":>7s} {"slack":>5s} '
            f'{"track mm":>9s} {"min N":>6s} {"trips":>5s} {"bad":>4s} {"sim lag s":>9s} '
            f'{"gen CPU":>8s} {"sim CPU":>8s}  load')
    for path, r in f['runs'].items():
        starved = '-' if math.isnan(r['starved_periods']) else f'{r["starved_periods"]:.0f}'
        lag = '-' if math.isnan(r['max_physics_lag_s']) else f'{r["max_physics_lag_s"]:.3f}'
        ctx.say(f'  {path:17s} {r["pauses"]:6d} {r["lapses"]:6d} {starved:>7s} '
                f'{r["slack_events"]:5.0f} {1e3 * r["max_tracking_error_m"]:9.3f} '
                f'{r["min_tension_n"]:6.2f} {r["watchdog_trips"]:5.0f} '
                f'{r["bad_commands"]:4.0f} {lag:>9s} {r["generator_cpu_percent"]:6.1f} % '
                f'{r["simulator_cpu_percent"]:6.1f} %  {r["loadavg_start"]:.1f}-'
                f'{r["loadavg_end"]:.1f}')
    for path, r in f['runs'].items():
        if r['bad_commands']:
            ctx.say(f'    {path}: bad commands by kind: {r["bad_command_kinds"]}')
    traj = f['runs']['cable_trajectory']
    verdicts = [
        ctx.target('faults_starved_periods', traj['starved_periods'], '<=', 0.0, 'count'),
        ctx.target('faults_slack_events', traj['slack_events'], '<=', 0.0, 'count'),
        ctx.target('faults_tracking_error_mm', 1e3 * traj['max_tracking_error_m'], '<=',
                   1e3 * TRACKING_TARGET_M, 'mm'),
        ctx.target('faults_generator_cpu_percent', traj['generator_cpu_percent'], '<=',
                   CPU_TARGET_PERCENT, '%')]
    ctx.say(f'    cable_trajectory: starved periods 0 {verdicts[0]}, slack events 0 '
            f'{verdicts[1]}, tracking error <= 1 mm {verdicts[2]}, generator <= '
            f'{CPU_TARGET_PERCENT:g} % of a core {verdicts[3]} (cable_setpoints: information)')
    ctx.say('    gen CPU: per second the generator ran (paused time left out), both topics '
            'subscribed (the one the simulator does not follow taken raw here at '
            + ', '.join(f'{t} {hz:.0f} Hz' for r in f['runs'].values()
                        for t, hz in r['other_topic_rate_hz'].items()) +
            '); sim lag: the largest lag of the simulator behind the clock (its own '
            'stalls, not the generator ones); counters over the window, tracking and '
            'tension since the simulator started')
    c = f['costs']
    ctx.say(f'  one stop tail: planned {c["stop_planning_ms"]:.2f} ms (stop_segments), looked '
            f'up {c["tail_ms"]:.3f} ms (Generator.stop_tail: the verified stop); one message '
            f'({c["points_median"]:.0f} points, {c["tail_points_median"]:.0f} in the tail, '
            f'{c["message_bytes_median"] / 1e3:.0f} kB): built {c["build_ms"]:.2f} ms + '
            f'serialised {c["encode_ms"]:.2f} ms + published {c["publish_ms"]:.2f} ms = '
            f'{c["message_ms"]:.2f} ms (medians in this process, lab ellipse at 2.26 rad/s)')


def main(argv: Optional[List[str]] = None) -> int:
    """Run only this section (``python -m cspr_dynamic_traj.bench.faults [--quick]``)."""
    quick = '--quick' in (sys.argv[1:] if argv is None else argv)
    ctx = Context(quick, text=True)
    ctx.section = 'faults'
    run(ctx)
    return 0 if all(t['pass'] for t in ctx.targets) else 1


if __name__ == '__main__':
    raise SystemExit(main())
