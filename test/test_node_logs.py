"""
The logs of both nodes, started as a user starts them and stopped by a signal.

``trajectory_generator`` and ``winch_simulator`` run from their console scripts with
config/lab_robot.yaml, both at their default rest, and get SIGINT (or SIGTERM) together, as
a launch file or a Ctrl-C to their process group gives it. A normal start and shutdown logs
no ERROR, WARN or FATAL line, no Python warning and no traceback: each node says in one INFO
line that it is up (rate, robot, topics), in one each state change and in one that it shuts
down, and exits with status 0. With the README's start and stop in between, the generator
logs each request and each phase change once, in order.
"""

import re
import signal
from typing import List

from conftest import new_domain_id
import live_nodes
import pytest

LAB = ['--center', '0', '0', '1.5', '--amplitude', '1.1', '0.9', '0.25',
       '--phase', '0', '1.5708', '0.6']
LINE = re.compile(r'^\[(?P<level>[A-Z]+)\] \[[0-9.]+\] \[(?P<logger>[\w.]+)\]: (?P<text>.*)$')
SIGNALS = [signal.SIGINT, signal.SIGTERM]
GENERATOR_UP = ('up: /cspr/trajectory_generator at 500 Hz (cable_trajectory 20 Hz, horizon '
                '0.5 s, stream thread); robot: anchors [[1.6, 0.0, 3.0], [-0.8, 1.4, 2.9], '
                '[-0.8, -1.4, 3.1]] m, mass 2 kg, gravity 9.81 m/s^2, tension_min 2 N, '
                'tension_max 200 N, cable_speed_max 4 m/s, accel_max 20 m/s^2, rest at '
                '[0.0, 0.0, 1.9] m; topics: publishing /cspr/cable_trajectory, '
                '/cspr/cable_setpoints, /cspr/reference/position, /cspr/reference/velocity, '
                '/cspr/reference/acceleration, /cspr/trajectory_generator/status, '
                '/cspr/trajectory_generator/markers, /diagnostics, subscribed to '
                '/cspr/joint_states, services /cspr/trajectory_generator/{check,start,'
                'change_frequency,rescale,move_center,stop}; robot state unknown until '
                '/cspr/joint_states shows it (state_timeout 3 s)')
# Known from joint_states at the rest both nodes default to, not assumed after a timeout.
KNOWN = 'robot state known: the robot rests where the generator says ([0.0, 0.0, 1.9] m)'
SIMULATOR_UP = ('up: /cspr/winch_simulator at 500 Hz, wall clock, commands on '
                '/cspr/cable_trajectory (trajectory_timeout 0.25 s, stamp_tolerance 0.25 s); '
                'robot: anchors [[1.6, 0.0, 3.0], [-0.8, 1.4, 2.9], [-0.8, -1.4, 3.1]] m, '
                'mass 2 kg, cable EA 50000 N, damping 10 N s/m, at rest at [0.0, 0.0, 1.9] m, '
                'physics substep 200.0 us (verlet); topics: publishing /cspr/joint_states, '
                '/cspr/winch_simulator/end_effector, /cspr/winch_simulator/tracking_error, '
                '/cspr/winch_simulator/slack_events, /diagnostics')
FOLLOWING = 'following /cspr/cable_trajectory'


def _lines(proc: live_nodes.Proc, logger: str, levels=('INFO',)) -> List[str]:
    """Return the texts of a node's log lines at ``levels``; fail on a line not its logger's."""
    out = []
    for line in proc.err.splitlines():
        match = LINE.match(line)
        assert match and match['logger'] == logger, f'not a {logger} log line: {line!r}'
        if match['level'] in levels:
            out.append(match['text'])
    return out


def _shutdown(kind: str, sig: int) -> str:
    """Return the pattern of a node's shutdown line after ``sig`` (both at rest)."""
    name = signal.Signals(sig).name
    if kind == 'generator':
        return (rf'shutting down \({name}\) at t = [0-9.]+ s in phase REST, after \d+ '
                r'trajectories and \d+ setpoints')
    return (rf'shutting down \({name}\) at sim time [0-9.]+ s, running(, holding the last '
            r'point)?: [1-9]\d* commands accepted, 0 bad, 0 slack events, 0 watchdog trips')


def _stop_both(procs: List[live_nodes.Proc], sig: int) -> None:
    """Signal both nodes at once, and check that both exit with status 0."""
    for proc in procs:
        proc.proc.send_signal(sig)
    codes = [proc.wait(30) for proc in procs]
    assert codes == [0, 0], '\n'.join(p.logs() for p in procs)
    for proc in procs:
        assert proc.out == '', proc.logs()
        print(f'\n--- {proc.name}\n{proc.err}', end='')


def _following(watcher: live_nodes.Watcher, periods: int) -> None:
    """Spin until the simulator's diagnostics count ``periods`` trajectories accepted."""
    from diagnostic_msgs.msg import DiagnosticArray
    accepted = [0]

    def take(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.hardware_id == 'cspr_winch_simulator':
                values = {kv.key: kv.value for kv in status.values}
                accepted[0] = int(values.get('commands accepted', 0))
    watcher.node.create_subscription(DiagnosticArray, '/diagnostics', take, 10)
    watcher.spin_until(lambda: accepted[0] >= periods, 60,
                       f'{periods} trajectories accepted by the simulator')


@pytest.mark.slow
@pytest.mark.parametrize('sig', SIGNALS, ids=['SIGINT', 'SIGTERM'])
def test_a_normal_start_and_shutdown_log_no_warning(tmp_path, sig):
    """Both up, the robot known, 1 s of stream followed, a signal: INFO lines only, one each."""
    domain = new_domain_id()
    watcher = live_nodes.Watcher(domain)
    procs = []
    try:
        procs = [live_nodes.user_node('generator', domain, tmp_path),
                 live_nodes.user_node('simulator', domain, tmp_path)]
        _following(watcher, 20)  # 20 Hz: a second of the stream
        _stop_both(procs, sig)
    finally:
        live_nodes.stop_all(procs)
        watcher.close()
    gen, sim = procs
    for proc in procs:
        assert live_nodes.bad_lines(proc.err) == [], proc.logs()
    levels = ('DEBUG', 'INFO', 'WARN', 'ERROR', 'FATAL')
    texts = _lines(gen, 'cspr.trajectory_generator', levels)
    assert texts[:2] == [GENERATOR_UP, KNOWN] and len(texts) == 3, texts
    assert re.fullmatch(_shutdown('generator', sig), texts[2]), texts[2]
    texts = _lines(sim, 'cspr.winch_simulator', levels)
    assert texts[:2] == [SIMULATOR_UP, FOLLOWING] and len(texts) == 3, texts
    assert re.fullmatch(_shutdown('simulator', sig), texts[2]), texts[2]


def _phase_chain(texts: List[str]) -> List[str]:
    """Return the phases the generator logged, checking that each change follows the last."""
    chain = ['REST']
    for text in texts:
        match = re.fullmatch(r'phase (\w+) -> (\w+) at t = [0-9.]+ s', text)
        assert match, text
        assert match[1] == chain[-1] and match[2] != match[1], (chain, text)
        chain.append(match[2])
    return chain


@pytest.mark.slow
def test_the_generator_logs_each_request_and_phase_change_once(tmp_path):
    """
    The README's start and stop on a fresh pair: one INFO line per request and phase change.

    The generator's log is checked whole. Of the simulator's, the INFO lines: whether a
    simulated drive keeps real time while it moves on a loaded machine is the subject of
    the stream tests, not of these lines.
    """
    domain = new_domain_id()
    procs = []
    try:
        procs = [live_nodes.user_node('generator', domain, tmp_path),
                 live_nodes.user_node('simulator', domain, tmp_path)]
        gen = procs[0]
        start = live_nodes.run_cli(['call', 'start', *LAB, '--omega', '2.26'], domain, tmp_path)
        assert start.proc.returncode == 0, start.logs()
        gen.wait_for(lambda: '-> PERIODIC' in gen.err, 60, 'the periodic motion')
        stop = live_nodes.run_cli(['call', 'stop'], domain, tmp_path)
        assert stop.proc.returncode == 0, stop.logs()
        gen.wait_for(lambda: 'RAMP_DOWN -> REST' in gen.err, 60, 'the rest after the stop')
        _stop_both(procs, signal.SIGINT)
    finally:
        live_nodes.stop_all(procs)
    gen, sim = procs
    assert live_nodes.bad_lines(gen.err) == [], gen.logs()
    texts = _lines(gen, 'cspr.trajectory_generator', ('DEBUG', 'INFO', 'WARN', 'ERROR', 'FATAL'))
    assert texts[:2] == [GENERATOR_UP, KNOWN], texts[:2]
    assert re.fullmatch(_shutdown('generator', signal.SIGINT), texts[-1]), texts[-1]
    middle = texts[2:-1]
    requests = [t.split(':')[0] for t in middle if t.startswith('accepted ')]
    assert requests == ['accepted start', 'accepted stop'], middle
    chain = _phase_chain([t for t in middle if not t.startswith('accepted ')])
    assert chain[-1] == 'REST' and {'RAMP_UP', 'PERIODIC', 'RAMP_DOWN'} <= set(chain), chain

    def first(needle: str) -> int:
        return next(i for i, text in enumerate(middle) if needle in text)
    # A request is logged when it is accepted, before the motion it makes.
    assert first('accepted start') < first('phase REST ->')
    assert first('-> PERIODIC') < first('accepted stop') < first('PERIODIC ->')
    texts = _lines(sim, 'cspr.winch_simulator')
    assert texts[:2] == [SIMULATOR_UP, FOLLOWING], texts
    assert texts[-1].startswith('shutting down (SIGINT) at sim time '), texts[-1]
