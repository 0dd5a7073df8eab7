"""
``cspr-traj demo --faults``: the demo on the wall clock, through generator faults.

The demo's processes, but the simulator runs on the wall clock and follows
``cable_trajectory`` (the fail-safe stream), as a real drive would. The demo's sequence
runs with three faults of the generator's process in it:

1. after the start, a 0.3 s SIGSTOP mid-ellipse (shorter than the 0.5 s horizon: the robot
   must go on along the ellipse, untouched);
2. after the frequency changes up and down, a 2 s SIGSTOP mid-ellipse (longer than the
   horizon: the robot must stop on the last trajectory's tail, at rest at the centre; the
   generator reports the lapse and moves nothing by itself), then a new ``start``;
3. after the centre shift, instead of the final ``stop``, a SIGKILL mid-ellipse: the robot
   must come to rest at the (shifted) centre on the tail.

"Mid-ellipse" is a poll on the generator's status (PERIODIC) and the robot's position
(outside the static workspace). Each fault gives a row of the table the demo prints: slack
events, tracking error, where the robot ended, when the drive's watchdog tripped.
"""

from typing import List, Tuple

from .fault_watch import kill, NS, Outcome, outcome, pause, rest_on_tail

SHORT_PAUSE_S = 0.3
LONG_PAUSE_S = 2.0
OBSERVE_S = 2.0
PATH = 'cable_trajectory'


def run_with_faults(session, steps: list, hold: float) -> Tuple[int, List[Outcome]]:
    """Run the demo's steps with the three faults; return (rejected steps, fault rows)."""
    start, up, down, _, shift, _ = steps
    session.wait_ready()
    rows: List[Outcome] = []
    sequence = [(start, _short_pause), (up, None), (down, _long_pause),
                (start, None), (shift, _kill)]
    for (kind, values), fault in sequence:
        if not session.step(kind, values, hold):
            return 1, rows
        if fault is not None:
            center = values.get('center', start[1]['center'])
            rows.append(fault(session, center))
            print(f'demo: fault {rows[-1].fault}: {rows[-1].slack} slack events, tracking '
                  f'error {1e3 * rows[-1].tracking_m:.3f} mm, {rows[-1].ended}', flush=True)
    return 0, rows


def _mid_ellipse(session) -> None:
    """Wait until the generator holds PERIODIC and the robot is outside the workspace."""
    session.watch.until(session.watch.mid_ellipse, 60.0, 'the robot mid-ellipse (PERIODIC, '
                        'outside the static workspace)', session.check_alive)


def _short_pause(session, center) -> Outcome:
    """SIGSTOP 0.3 s mid-ellipse: the ellipse goes on."""
    watch = session.watch
    _mid_ellipse(session)
    held = pause(watch, session.generator, SHORT_PAUSE_S, session.check_alive,
                 lambda: session.procs.check_alive('simulator', 'recorder'))
    watch.for_seconds(OBSERVE_S, session.check_alive)
    lapses = int(watch.stream().get('lapses', 0)) - held.lapses0
    return outcome(watch, f'SIGSTOP {SHORT_PAUSE_S:g} s mid-ellipse', PATH, held.stop_ns,
                   held.slack0, center, f'stall seen {held.gap_ns / NS:.3f} s, {lapses} '
                   f'lapse(s), phase {watch.phase()}')


def _long_pause(session, center) -> Outcome:
    """SIGSTOP 2 s mid-ellipse: the robot stops on the tail; the generator says so."""
    watch = session.watch
    _mid_ellipse(session)
    held = pause(watch, session.generator, LONG_PAUSE_S, session.check_alive,
                 lambda: session.procs.check_alive('simulator', 'recorder'))
    since = rest_on_tail(watch, held.stop_ns, held.last.end_ns, session.check_alive)
    watch.until(lambda: watch.phase() == 'REST', 10.0, 'phase REST', session.check_alive)
    lapse = watch.stream().get('last_lapse') or {}
    rested = 'never' if since is None else f'{(since - held.last.end_ns) / NS:+.3f} s'
    return outcome(watch, f'SIGSTOP {LONG_PAUSE_S:g} s mid-ellipse', PATH, held.stop_ns,
                   held.slack0, center, f'at rest {rested} after the tail end; lapse '
                   f'reported: {"yes" if lapse else "no"}, phase {watch.phase()}')


def _kill(session, center) -> Outcome:
    """SIGKILL mid-ellipse: the robot comes to rest at the centre on the tail."""
    watch = session.watch
    _mid_ellipse(session)
    slack0 = watch.slack_events()
    session.running.remove('generator')
    killed_ns, last = kill(watch, session.generator, session.check_alive)
    since = rest_on_tail(watch, killed_ns, last.end_ns, session.check_alive)
    rested = 'never' if since is None else f'{(since - last.end_ns) / NS:+.3f} s'
    return outcome(watch, 'SIGKILL mid-ellipse', PATH, killed_ns, slack0, center,
                   f'at rest {rested} after the tail end')
