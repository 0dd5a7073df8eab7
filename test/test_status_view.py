"""
``cspr-traj status``: the view's content, which diagnostics it picks, and a real run.

The view is built from a real plan's status (offline); StatusWatch is driven in-process with
spin_once; the real-process test follows a start/stop sequence of the node pair in text and
JSON and checks every phase is shown, in order.
"""

import json
import math
from pathlib import Path
import time

from conftest import new_domain_id
from cspr_dynamic_traj import cli
from cspr_dynamic_traj.core.transitions import Options
from cspr_dynamic_traj.generator import Generator, plain_data, request_from_values
from cspr_dynamic_traj.requests import robot_from_file
from cspr_dynamic_traj.status_view import _json_text, segment_view, StatusWatch, to_text
import live_nodes
import pytest

ROBOT_FILE = str(Path(__file__).resolve().parents[1] / 'config' / 'lab_robot.yaml')
SMALL = {'center': [0.0, 0.0, 1.5], 'amplitude': [0.3, 0.3, 0.1],
         'phase': [0.0, math.pi / 2, 0.6], 'omega': 2.26}
SEQUENCE = ['REST', 'RAMP_UP', 'PERIODIC', 'RAMP_DOWN', 'REST']


def _status_after_start() -> dict:
    """Return the ~/status right after an accepted start, as the generator publishes it."""
    robot = robot_from_file(ROBOT_FILE)
    gen = Generator(robot, Options(frequency_law='quintic'), [0.0, 0.0, 1.5], 0.1)
    assert gen.handle('start', request_from_values(SMALL), 0.0).success
    status = plain_data(gen.status(0.0))
    status.update(origin_stamp_ns=0, robot_state='known', robot_state_detail='test')
    return status


def _view(status: dict, simulator: dict = None) -> dict:
    from cspr_dynamic_traj.status_view import generator_view, simulator_view
    health = {'name': 'trajectory_generator: generator', 'level': 'OK',
              'message': 'streaming', 'values': {}}
    return {'namespace': '/cspr',
            'generator': generator_view('/cspr/trajectory_generator', status, health),
            'simulator': simulator_view(simulator)}


def test_segment_margins_are_the_distances_to_the_limits():
    status = _status_after_start()
    ramp = status['pending'][0]
    assert ramp['phase'] == 'RAMP_UP'
    view = segment_view(ramp, status['robot'])
    assert view['duration'] == pytest.approx(ramp['duration'])
    # How much longer than the exact minimum the chosen duration is (never shorter).
    assert view['margin']['duration'] == pytest.approx(ramp['duration'] / ramp['exact'] - 1)
    assert view['margin']['duration'] >= 0.0
    assert view['margin']['tension_min'] == pytest.approx(ramp['min_tension'] - 2.0)
    assert view['margin']['tension_max'] == pytest.approx(200.0 - ramp['max_tension'])
    assert view['margin']['cable_speed_max'] == pytest.approx(4.0 - ramp['max_cable_speed'])
    hold = segment_view(status['pending'][1], status['robot'])
    assert hold['phase'] == 'PERIODIC' and hold['duration'] is None and hold['margin'] == {}


def test_no_limit_no_margin():
    status = _status_after_start()
    robot = dict(status['robot'], tension_max=0.0, cable_speed_max=math.inf)
    margin = segment_view(status['pending'][0], robot)['margin']
    assert set(margin) == {'duration', 'tension_min'}


def test_text_names_phase_segments_robot_state_and_simulator():
    simulator = {'name': '/cspr/winch_simulator: simulated cable drive', 'level': 'WARN',
                 'message': 'cable 2 slack', 'values': {
                     'watchdog': 'ok', 'watchdog trips': '0', 'slack events': '3',
                     'slack cables now': '2', 'max tracking error [m]': '0.00123',
                     'sim time [s]': '12.5', 'latency_p50_ms': '0.4'}}
    view = _view(_status_after_start(), simulator)
    lines = to_text(view).splitlines()
    assert lines[0] == '/cspr'
    assert lines[1] == 'generator  /cspr/trajectory_generator: OK streaming'
    assert lines[2].startswith('  phase    REST (plan time 0.000 s)')
    assert lines[3] == '  robot    known: test'
    assert lines[4].startswith('  active   REST')
    ramp = view['generator']['pending'][0]
    assert lines[5].startswith(
        f'  pending  RAMP_UP          from 0.100 s, {ramp["duration"]:.3f} s; exact '
        f'{ramp["exact"]:.3f} s, +{100 * ramp["margin"]["duration"]:.1f} %, bound '
        f'{ramp["bound"]:.3f} s; tension {ramp["min_tension"]:.2f} N '
        f'(+{ramp["min_tension"] - 2.0:.2f} N over the minimum)'), lines[5]
    assert lines[6].startswith('  pending  PERIODIC') and 'open-ended' in lines[6]
    assert lines[7] == 'simulator  /cspr/winch_simulator: WARN cable 2 slack'
    assert lines[8] == ('  watchdog ok (0 trips); slack events 3 (slack now: 2); max tracking '
                        'error 1.23 mm')
    sim = view['simulator']
    assert sim['values']['slack events'] == 3 and 'sim time [s]' not in sim['values']
    assert 'latency_p50_ms' not in sim['values']  # moves with every report: no reprint


def test_json_is_one_line_with_nan_and_inf_as_null():
    status = _status_after_start()
    status['pending'][0]['bound'] = math.inf
    text = _json_text(_view(status, {'name': '/cspr/winch_simulator: simulated cable drive',
                                     'level': 'OK', 'message': 'running',
                                     'values': {'max tracking error [m]': 'nan'}}))
    assert '\n' not in text
    data = json.loads(text)
    assert data['generator']['pending'][0]['bound'] is None
    assert data['simulator']['values']['max tracking error [m]'] is None
    assert data['generator']['robot_state'] == 'known'


@pytest.mark.parametrize('argv, needle', [
    (['--ns', 'two words'], "--ns: got 'two words'; accepted: a namespace such as /cspr"),
    (['--timeout', '-2'], '--timeout: got -2.0; accepted: a finite number of seconds >= 0'),
])
def test_bad_arguments_give_one_line_and_status_2(capsys, argv, needle):
    assert cli.main(['status', *argv]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith('cspr-traj status: error: '), lines
    assert needle in lines[0]


def test_watch_picks_its_own_namespace_from_diagnostics():
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=new_domain_id())
    node = rclpy.create_node('status_test', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        status = node.create_publisher(String, '/lab2/trajectory_generator/status', latched)
        status.publish(String(data='phase: PERIODIC\nrobot_state: known\n'))
        diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        watch = StatusWatch(node, '/lab2')

        def sim(ns, message):
            return DiagnosticStatus(name=f'{ns}/winch_simulator: simulated cable drive',
                                    hardware_id='cspr_winch_simulator', message=message)
        msg = DiagnosticArray(status=[
            sim('/cspr', 'other robot'), sim('/lab2/sub', 'nested namespace'),
            DiagnosticStatus(name='trajectory_generator: generator',
                             hardware_id='/cspr/trajectory_generator', message='other'),
            sim('/lab2', 'ours'),
            DiagnosticStatus(name='trajectory_generator: generator', level=DiagnosticStatus.WARN,
                             hardware_id='/lab2/trajectory_generator', message='ours too')])
        deadline = time.monotonic() + 10.0
        while not watch.complete:
            assert time.monotonic() < deadline, watch.view()
            diagnostics.publish(msg)
            executor.spin_once(timeout_sec=0.05)
        view = watch.view()
        assert view['generator']['phase'] == 'PERIODIC'
        assert (view['generator']['level'], view['generator']['message']) == ('WARN', 'ours too')
        assert view['simulator']['message'] == 'ours'
        assert view['simulator']['node'] == '/lab2/winch_simulator'
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def _phases_in_text(text: str) -> list:
    return [line.split()[1] for line in text.splitlines() if line.startswith('  phase    ')]


def _phases_in_json(text: str) -> list:
    return [(json.loads(line)['generator'] or {}).get('phase') for line in text.splitlines()]


def _in_order(phases: list) -> bool:
    """Whether SEQUENCE appears, in order, among the phases shown (repeats collapsed)."""
    shown = [p for k, p in enumerate(phases) if k == 0 or phases[k - 1] != p]
    it = iter(shown)
    return all(any(p == want for p in it) for want in SEQUENCE)


@pytest.mark.slow
def test_status_follows_a_start_stop_sequence_of_the_running_pair(tmp_path):
    """Every phase of start, stop in order, in text and JSON; once-views mid-run."""
    domain = new_domain_id()
    procs = []
    try:
        # 100 Hz: the view does not depend on the rate, and the shared 2-core machine is
        # spared four 500 Hz processes' load.
        procs = live_nodes.start_pair(domain, tmp_path, '-p', 'control_rate:=100.0',
                                      rest=live_nodes.REST)
        text = live_nodes.cli('status', ['status', '--follow'], domain, tmp_path)
        js = live_nodes.cli('status_json', ['status', '--follow', '--json'], domain, tmp_path)
        procs += [text, js]
        # Both views are up and show the pair at rest before the sequence begins: the robot
        # is known at once now, and a start typed meanwhile would be ramping already.
        for proc, phases in ((text, _phases_in_text), (js, _phases_in_json)):
            proc.wait_for(lambda: phases(proc.out)[:1] == ['REST'], 60, 'the view at REST')
        start = live_nodes.run_cli(['call', 'start', *live_nodes.SMALL], domain, tmp_path)
        assert start.proc.returncode == 0, start.logs()
        for proc, phases in ((text, _phases_in_text), (js, _phases_in_json)):
            proc.wait_for(lambda: 'PERIODIC' in phases(proc.out), 30, 'PERIODIC')
        once = live_nodes.run_cli(['status'], domain, tmp_path)
        once_json = live_nodes.run_cli(['status', '--json'], domain, tmp_path)
        stop = live_nodes.run_cli(['call', 'stop'], domain, tmp_path)
        assert stop.proc.returncode == 0, stop.logs()
        for proc, phases in ((text, _phases_in_text), (js, _phases_in_json)):
            proc.wait_for(lambda: _in_order(phases(proc.out)), 30, ' -> '.join(SEQUENCE))
        for proc in (text, js):
            assert proc.stop() == 0
            assert live_nodes.bad_lines(proc.out + proc.err) == [], proc.logs()
        print(f'\nstatus --follow showed: {_phases_in_text(text.out)}')
    finally:
        live_nodes.stop_all(procs)
    assert once.proc.returncode == 0 and once.err == '', once.logs()
    assert once.out.splitlines()[0].endswith('  /cspr'), once.out
    assert '  phase    PERIODIC' in once.out and '  robot    known: ' in once.out
    data = json.loads(once_json.out)
    assert data['generator']['phase'] == 'PERIODIC'
    assert data['generator']['robot_state'] == 'known'
    assert data['generator']['active']['phase'] == 'PERIODIC'
    # The simulator's part, from the follow views (a once-view waits for it only a while).
    assert 'simulator  /cspr/winch_simulator: OK running' in text.out
    views = [json.loads(line) for line in js.out.splitlines()]
    sims = [v['simulator'] for v in views
            if v['simulator'] and v['simulator']['values'].get('state') == 'running']
    assert sims and all(isinstance(s['values']['slack events'], int) for s in sims)
    assert {s['values']['watchdog'] for s in sims} >= {'ok'}
    ramps = [v['generator']['active'] for v in views
             if v['generator'] and v['generator']['phase'] == 'RAMP_DOWN']
    assert ramps and ramps[0]['margin']['duration'] == \
        pytest.approx(ramps[0]['duration'] / ramps[0]['exact'] - 1)
    assert ramps[0]['margin']['duration'] >= 0.0


def test_status_of_a_namespace_without_generator_says_so(tmp_path):
    proc = live_nodes.run_cli(['status', '--ns', 'elsewhere', '--timeout', '1'],
                              new_domain_id(), tmp_path)
    assert proc.proc.returncode == 3, proc.logs()
    assert 'generator  no status from /elsewhere/trajectory_generator' in proc.out
    assert 'simulator  no diagnostics' in proc.out
    assert proc.err == ''
