"""cspr-traj plan: JSON report, CSV samples, duration modes, exit codes, nothing partial."""

import csv
import json
import os
import subprocess
import sys

from conftest import cli_in_process
import numpy as np
import pytest
from reference import solve_tensions

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config')
FIG2_PLAN = os.path.join('config', 'fig2_plan.yaml')
ANCHORS = np.array([[2.0, 1.0, 0.0], [-3.0, -2.0, 0.0], [-1.0, 3.0, 0.0]])
COLUMNS = ['t', 'x', 'y', 'z', 'vx', 'vy', 'vz', 'ax', 'ay', 'az', 'rho1', 'rho2', 'rho3',
           'rhodot1', 'rhodot2', 'rhodot3', 'tau1', 'tau2', 'tau3', 'segment']
KINDS = ['start', 'hold', 'change_frequency', 'rescale', 'move_center', 'stop', 'rest']
TRANSITIONS = {'start', 'change_frequency', 'rescale', 'move_center', 'stop'}


def _run(*args):
    return subprocess.run([sys.executable, '-m', 'cspr_dynamic_traj.cli', 'plan', *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)


def _run_in_process(*args):
    return cli_in_process('plan', *args)


def _read_csv(path):
    with open(path, newline='', encoding='utf-8') as stream:
        rows = list(csv.reader(stream))
    header, body = rows[0], rows[1:]
    data = np.array([[float(x) for x in row[:-1]] for row in body])
    return header, data, [row[-1] for row in body]


@pytest.fixture(scope='module')
def fig2(tmp_path_factory):
    """Plan the shipped example once: (JSON report, CSV header, data, segment names)."""
    out = tmp_path_factory.mktemp('plan') / 'out.csv'
    result = _run(FIG2_PLAN, '--json', '--csv', str(out), '--rate', '200')
    assert result.returncode == 0, result.stderr
    assert result.stderr == ''
    return (json.loads(result.stdout),) + _read_csv(out)


def test_fig2_json_report(fig2):
    """Segments in order with kind, t_start, duration, bound, exact and min_tension."""
    report = fig2[0]
    assert report['feasible'] is True
    segments = report['segments']
    assert [s['kind'] for s in segments] == KINDS
    for s in segments:
        assert {'kind', 't_start', 'duration', 'bound', 'exact', 'min_tension'} <= set(s)
    for a, b in zip(segments[:-1], segments[1:]):
        assert b['t_start'] == pytest.approx(a['t_start'] + a['duration'], abs=1e-9)
    for s in segments[:-1]:
        assert s['min_tension'] >= 0.0
        assert s['law'] == s['frequency_law'] == 'quintic'
        assert len(s['p_dc']) == len(s['p_ds']) == 3 and s['phase']
        if s['kind'] in TRANSITIONS:
            assert s['mode'] == 'exact'
            assert s['bound'] >= s['exact'] > 0.0 and s['duration'] >= s['exact']
            assert s['window'] == pytest.approx([s['duration'], 1.1 * s['duration']])
            assert s['margin_held'] >= s['margin_required'] > 0.0
            assert s['margin_required'] <= 0.5 and 'dense direct solve' in s['verified']
            assert s['max_accel'] <= 50.0
        else:
            assert s['bound'] is None and s['exact'] is None
    assert segments[1]['duration'] == pytest.approx(3 * 2 * np.pi / 2.0, rel=1e-12)
    last = segments[-1]
    assert last['duration'] is None and last['min_tension'] is None
    assert report['duration'] == pytest.approx(last['t_start'], abs=1e-12)
    assert report['options'] == {'duration_mode': 'exact', 'tension_margin': 0.5,
                                 'duration_tolerance': 0.1, 'motion_law': 'quintic',
                                 'frequency_law': 'quintic', 'control_rate': 500.0}
    assert report['robot']['accel_max'] == 50.0
    assert report['robot']['anchors'] == ANCHORS.tolist()
    frequency = segments[2]
    assert frequency['omega'] == [2.0, 2.5]
    assert frequency['range'] == pytest.approx([1.36593, 2.71304], abs=1e-5)


def test_fig2_csv_samples(fig2):
    """Columns, 200 Hz rows over the plan, and tensions from an independent solve of p, a."""
    report, header, data, names = fig2
    assert header == COLUMNS
    duration = report['duration']
    assert abs(len(data) - (duration * 200 + 1)) <= 1
    t = data[:, 0]
    np.testing.assert_allclose(np.diff(t), 0.005, atol=1e-8)
    assert t[0] == 0.0 and t[-1] == pytest.approx(duration, abs=0.005)
    p, v, a = data[:, 1:4], data[:, 4:7], data[:, 7:10]
    rho, rho_dot, tau = data[:, 10:13], data[:, 13:16], data[:, 16:19]
    expected = solve_tensions(ANCHORS, 1.0, 9.81, p, a)
    np.testing.assert_allclose(tau, expected, rtol=1e-6, atol=1e-6)
    assert tau.min() >= -1e-6
    diff = p[:, None, :] - ANCHORS[None]
    np.testing.assert_allclose(rho, np.linalg.norm(diff, axis=2), rtol=1e-7)
    np.testing.assert_allclose(rho_dot, np.einsum('nij,nj->ni', diff, v) / rho, atol=1e-6)
    # smooth samples: the CSV's velocity and acceleration are the derivatives of its samples
    h = 0.005
    np.testing.assert_allclose((p[2:] - p[:-2]) / (2 * h), v[1:-1], atol=5e-3)
    np.testing.assert_allclose((v[2:] - v[:-2]) / (2 * h), a[1:-1], atol=0.2)
    # the segment column follows the report's timeline; the plan ends at rest
    for s in report['segments'][:-1]:
        inside = (t > s['t_start'] + 1e-6) & (t < s['t_start'] + s['duration'] - 1e-6)
        assert set(np.array(names)[inside]) <= {s['kind']}
    assert names[-1] == 'rest'
    np.testing.assert_allclose(p[-1], [-0.8, 1.1, -2.1], atol=1e-9)
    assert np.abs(v[-1]).max() < 1e-9 and np.abs(a[-1]).max() < 1e-9


def test_duration_mode_bound(tmp_path):
    """--duration-mode bound: every transition lasts exactly its bound."""
    out = tmp_path / 'b.csv'
    result = _run(FIG2_PLAN, '--json', '--duration-mode', 'bound', '--csv', str(out),
                  '--rate', '50')
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report['options']['duration_mode'] == 'bound'
    transitions = [s for s in report['segments'] if s['kind'] in TRANSITIONS]
    assert len(transitions) == 5
    for s in transitions:
        assert s['duration'] == s['bound'] and s['mode'] == 'bound'
        assert s['bound'] >= s['exact']
    _, data, _ = _read_csv(out)
    assert abs(len(data) - (report['duration'] * 50 + 1)) <= 1


def test_readable_report(tmp_path):
    """Without --json: a table and the CSV path."""
    out = tmp_path / 'r.csv'
    result = _run(FIG2_PLAN, '--csv', str(out), '--rate', '20')
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith('PLANNED: 7 segments, ')
    assert 'move_center' in result.stdout and f'wrote {out}' in result.stdout
    assert out.exists()


def _request(tmp_path, body, head=None):
    request = tmp_path / 'plan.yaml'
    head = head or ('robot: fig2_robot.yaml\nellipse: {center: [-1, 1, -2], '
                    'semi_axes: [1.2, 1.2], normal: [1, 2, -3]}\nomega: 2.0\n')
    request.write_text(head + body)
    return str(request)


def _never_written(tmp_path, body, cases):
    """Plan ``body`` with --json and a CSV that must not appear: (result, CSV path)."""
    out = tmp_path / 'never.csv'
    run = _run if body == cases[0][0] else _run_in_process  # the first case: a real process
    return run(_request(tmp_path, body), '--json', '--csv', str(out)), out


INFEASIBLE = [
    ('sequence: [{start: {omega: 3.1}}]\n',
     'omega 3.1 rad/s is outside the admissible range [1.366, 2.713] rad/s of the target '
     'ellipse'),
    ('sequence: [{start: {}}, {change_frequency: {omega: 3.1}}]\n',
     'omega 3.1 rad/s is outside the admissible range [1.366, 2.713] rad/s of the ellipse'),
    ('sequence: [{start: {}}, {rescale: {factor: 3}}]\n',
     'the ellipse scaled by 3 is infeasible'),
    ('sequence: [{start: {}}, {move_center: {center: [5, 5, -2]}}]\n',
     'the ellipse about [5.0, 5.0, -2.0] is infeasible'),
    ('sequence: [{start: {duration: 0.5}}]\n',
     'duration 0.5 s is unsafe: cable 1 tension falls to -18.33 N < tension_min 0 N'),
]


@pytest.mark.parametrize('body, needle', INFEASIBLE)
def test_infeasible_exit_1_nothing_written(tmp_path, body, needle):
    """Well-formed but infeasible: exit 1, JSON says so with the reason, no CSV."""
    result, out = _never_written(tmp_path, body, INFEASIBLE)
    assert result.returncode == 1, (result.stdout, result.stderr)
    report = json.loads(result.stdout)
    assert report['feasible'] is False and report['segments'] == []
    assert needle in report['reason']
    assert not out.exists()


def test_infeasible_readable(tmp_path):
    """Without --json an infeasible plan prints one INFEASIBLE line with the numbers."""
    out = tmp_path / 'never.csv'
    body, needle = INFEASIBLE[0]
    result = _run(_request(tmp_path, body), '--csv', str(out))
    assert result.returncode == 1 and result.stdout.startswith('INFEASIBLE: step 1 (start): ')
    assert needle in result.stdout and not out.exists()


MALFORMED = [
    ('sequence: [{start: {}}, {rescale: {factor: -1}}]\n', 'sequence[2].rescale.factor'),
    ('sequence: [{start: {}}, {rescale: {factor: 0}}]\n', 'sequence[2].rescale.factor'),
    ('sequence: [{start: {duration: 0}}]\n', 'sequence[1].start.duration: got 0.0'),
    ('sequence: [{start: {duration: -3}}]\n', 'sequence[1].start.duration: got -3.0'),
    ('sequence: [{start: {}}, {jump: {}}]\n', "sequence[2]: unknown step 'jump'"),
    ('sequence: [{start: {}}, {hold: {periods: 1, speed: 2}}]\n',
     'sequence[2].hold.speed: unknown key'),
    ('sequence: [{start: {}}, {hold: {periods: 1, duration: 2}}]\n',
     'sequence[2].hold: needs exactly one of periods or duration'),
    ('sequence: [{start: {omega: 3.1}}, {hold: {periods: 1, duration: 2}}]\n',
     'sequence[2].hold: needs exactly one of periods or duration'),
    ('sequence: []\n', 'sequence: empty'),
    ('sequence: {start: {}}\n', 'sequence: got a mapping'),
    ("sequence: 'start'\n", 'sequence: got a string'),
    ('sequence: 3\n', 'sequence: got a number'),
    ('sequence: [{hold: {periods: 2}}, {start: {}}]\n',
     'sequence[1].hold: the robot is at rest (accepted: a start first'),
    ('sequence: [{stop: {}}]\n', 'sequence[1].stop: the robot is at rest'),
    ('sequence: [{start: {}}, {start: {}}]\n',
     'sequence[2].start: the robot is already moving (since sequence[1])'),
    ('sequence: [{start: {omega: 1e200}}]\n',
     'sequence[1].start.omega: got 1e+200 rad/s, above the physical bound 10000 rad/s'),
    ("sequence: [{start: {omega: '2'}}]\n", "sequence[1].start.omega: got '2'"),
    ("sequence: [{start: {}}, {hold: {duration: '2'}}]\n", "sequence[2].hold.duration: got '2'"),
    ('sequence: [{start: {}}]\nsequence: [{stop: {}}]\n', "duplicate key 'sequence'"),
    ('sequence: [{start: {duration: 3, duration: 4}}]\n', "duplicate key 'duration'"),
    ('sequence: [{start: {}}]\ntension_margin: -1\n', 'tension_margin'),
    ("sequence: [{start: {}}]\ntension_margin: '0.5'\n", "tension_margin: got '0.5'"),
    ('sequence: [{start: {}}]\nduration_tolerance: 2\n', 'duration_tolerance'),
    ('sequence: [{start: {}}]\nmotion_law: lspb\n', 'motion_law'),
    ('sequence: [{start: {}}]\nfrequency_law: cubic\n', 'frequency_law'),
    ('sequence: [{start: {}}]\ncontrol_rate: 1e6\n', 'control_rate'),
    ('sequence: [{start: {}}]\nsafety_margin: 0.1\n', 'safety_margin: unknown key'),
    ('steps: [{start: {}}]\nsequence: [{start: {}}]\n', 'steps: unknown key'),
    ('sequence: [{start: {}}]\nduration_mode: fast\n', 'duration_mode'),
    ('sequence: [{start: {}}, {move_center: {center: [1, 2]}}]\n',
     'sequence[2].move_center.center'),
    ('sequence: [{start: {}}, {move_center: {center: [-1, 1, -3], omega: 1.5, '
     'duration: 3}}]\n', 'sequence[2].move_center.duration'),
]


@pytest.mark.parametrize('body, needle', MALFORMED)
def test_malformed_exit_2_one_line(tmp_path, body, needle):
    """Malformed: exit 2, one line on stderr naming the field, no traceback, no CSV."""
    result, out = _never_written(tmp_path, body, MALFORMED)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert result.stdout == ''
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in result.stderr
    assert lines[0].startswith('cspr-traj plan: error: ') and needle in lines[0]
    assert not out.exists()


def test_bad_rate_and_missing_omega(tmp_path):
    """--rate outside [1, 100000] Hz and a start without any omega: exit 2."""
    request = _request(tmp_path, 'sequence: [{start: {}}]\n')
    for rate in ('0', '-5', 'nan', '1e6'):
        result = _run(request, '--rate', rate)
        assert result.returncode == 2 and '--rate' in result.stderr, (rate, result.stderr)
    head = ('robot: fig2_robot.yaml\nellipse: {center: [-1, 1, -2], semi_axes: [1.2, 1.2], '
            'normal: [1, 2, -3]}\n')
    result = _run(_request(tmp_path, 'sequence: [{start: {}}]\n', head))
    assert result.returncode == 2 and 'sequence[1].omega: missing' in result.stderr
    result = _run(os.path.join(tmp_path, 'missing.yaml'))
    assert result.returncode == 2 and 'no such file' in result.stderr


def _plan(tmp_path, body, head=None, *extra, run=_run):
    """Run plan --json --csv on a request: (exit status, report, CSV data, segment names)."""
    out = tmp_path / 'plan.csv'
    result = run(_request(tmp_path, body, head), '--json', '--csv', str(out), *extra)
    assert result.returncode in (0, 1), result.stderr
    report = json.loads(result.stdout)
    if result.returncode:
        return result.returncode, report, None, None
    _, data, names = _read_csv(out)
    return 0, report, data, names


def _csv_limits(report, data, robot):
    """Tensions (recomputed from the CSV's p and a) and |a| of every CSV row."""
    anchors = np.array(robot['anchors'])
    tau = solve_tensions(anchors, robot['mass'], robot['gravity'], data[:, 1:4], data[:, 7:10])
    return tau, np.linalg.norm(data[:, 7:10], axis=1)


def test_csv_never_exceeds_accel_max_or_tension_max(tmp_path):
    """Random robots with tight limits: recomputed from the CSV, no row breaks a limit."""
    rng = np.random.default_rng(9)
    accepted = binding = 0
    for number in range(14):
        anchors = np.column_stack([rng.uniform(-3, 3, (3, 2)), rng.uniform(2, 4, 3)])
        mass = float(rng.uniform(0.5, 3.0))
        center = anchors.mean(axis=0) - [0.0, 0.0, float(rng.uniform(1.5, 2.5))]
        tmax, amax = float(rng.uniform(1.0, 1.6)) * mass * 9.81, float(rng.uniform(5.0, 12.0))
        head = (f'robot: {{anchors: {anchors.tolist()}, mass: {mass!r}, tension_max: {tmax!r}, '
                f'accel_max: {amax!r}}}\nellipse: {{center: {center.tolist()}, amplitude: '
                f'{rng.uniform(0.1, 0.6, 3).tolist()}, phase: '
                f'{rng.uniform(-3, 3, 3).tolist()}}}\n')
        check = tmp_path / f'check{number}.yaml'
        check.write_text(head)
        # 14 robots: in-process (other tests run plan as a process).
        ranges = json.loads(cli_in_process('check', str(check), '--json').stdout)
        limited = ranges.get('limited') or {}
        if not limited.get('omega_max'):
            continue
        lo, hi = limited['omega_min'], limited['omega_max']
        omegas = [float(lo + f * (hi - lo)) for f in rng.uniform(0.15, 0.85, 2)]
        body = (f'omega: {omegas[0]!r}\nsequence: [{{start: {{}}}}, {{hold: {{periods: 1}}}}, '
                f'{{change_frequency: {{omega: {omegas[1]!r}}}}}, {{rescale: {{factor: 0.9}}}}, '
                '{stop: {}}]\n')
        status, report, data, _ = _plan(tmp_path, body, head, '--rate', '2000',
                                        run=_run_in_process)
        if status:
            continue
        accepted += 1
        tau, accel = _csv_limits(report, data, report['robot'])
        assert tau.max() <= tmax * (1 + 1e-6), (number, tau.max(), tmax)
        assert accel.max() <= amax * (1 + 1e-6), (number, accel.max(), amax)
        assert tau.min() >= -1e-6
        binding += accel.max() > 0.97 * amax or tau.max() > 0.97 * tmax
    assert accepted >= 5 and binding >= 2, (accepted, binding)


def test_stop_at_omega_max_goes_through_a_frequency_change(tmp_path):
    """A stop at 0.999 omega_max is accepted: a frequency change to mid-range first."""
    omega = 0.999 * 2.7130357938745697
    head = ('robot: fig2_robot.yaml\nellipse: {center: [-1, 1, -2], semi_axes: [1.2, 1.2], '
            f'normal: [1, 2, -3]}}\nomega: {omega!r}\n')
    status, report, data, names = _plan(
        tmp_path, 'sequence: [{start: {}}, {hold: {periods: 1.3}}, {stop: {}}]\n', head)
    assert status == 0, report
    kinds = [s['kind'] for s in report['segments']]
    assert kinds == ['start', 'hold', 'change_frequency', 'stop', 'rest']
    change, stop = report['segments'][2:4]
    assert 'Sec. 6.1 remedy before the stop' in change['reason']
    assert change['omega'][1] == pytest.approx(0.5 * (1.3659339127 + 2.7130357939), rel=1e-6)
    tau, _ = _csv_limits(report, data, report['robot'])
    assert tau.min() >= -1e-6
    inside = np.array(names) == 'stop'
    assert tau[inside].min() >= stop['margin_required'] - 1e-6
    readable = _run(_request(tmp_path, 'sequence: [{start: {}}, {stop: {}}]\n', head)).stdout
    assert 'Sec. 6.1 remedy before the stop' in readable


def test_long_centre_shift_through_a_chain_keeps_the_margin(tmp_path):
    """A 2.4 m circle from 1 m to 12 m deep: a chain, CSV tensions above every margin."""
    head = ('robot: fig2_robot.yaml\nellipse: {center: [-1, 1, -1], semi_axes: [2.4, 2.4], '
            'normal: [0, 0, 1]}\nomega: 3.0\ntension_margin: 0.2\n')
    body = 'sequence: [{start: {}}, {move_center: {center: [-1, 1, -12], omega: 0.9}}]\n'
    status, report, data, names = _plan(tmp_path, body, head, '--rate', '500')
    assert status == 0, report
    segments = report['segments']
    shifts = [s for s in segments if s['kind'] == 'move_center']
    assert len(shifts) >= 3 and shifts[-1]['center'][1] == [-1.0, 1.0, -12.0]
    tau, _ = _csv_limits(report, data, report['robot'])
    t = data[:, 0]
    for s in segments[:-1]:
        if s['kind'] not in TRANSITIONS:
            continue
        inside = (t >= s['t_start']) & (t <= s['t_start'] + s['duration'])
        assert s['margin_required'] == pytest.approx(0.2)
        assert tau[inside].min() >= 0.2 - 1e-6, (s['kind'], s['t_start'], tau[inside].min())


def test_given_durations_slower_than_the_chosen_ones_are_accepted(fig2, tmp_path):
    """Each transition of the Fig. 2 plan, given 1.05x or 1.1x its duration: accepted."""
    segments = [s for s in fig2[0]['segments'] if s['kind'] in TRANSITIONS]
    steps = {'start': '{}', 'change_frequency': '{omega: 2.5}', 'rescale': '{factor: 1.2}',
             'move_center': '{center: [-0.8, 1.1, -2.1]}', 'stop': '{}'}
    for factor in (1.05, 1.1):
        entries = [f"{{start: {{duration: {factor * segments[0]['duration']!r}}}}}",
                   '{hold: {periods: 3}}']
        for s in segments[1:]:
            entries.append(f"{{{s['kind']}: {steps[s['kind']][:-1]}"
                           f"{', ' if steps[s['kind']] != '{}' else ''}"
                           f"duration: {factor * s['duration']!r}}}}}")
        status, report, data, _ = _plan(tmp_path, 'sequence: [' + ', '.join(entries) + ']\n')
        assert status == 0, report
        given = [s for s in report['segments'] if s['kind'] in TRANSITIONS]
        assert all(s['mode'] == 'given' for s in given)
        assert [s['duration'] for s in given] == pytest.approx(
            [factor * s['duration'] for s in segments], rel=1e-12)
        assert _csv_limits(report, data, report['robot'])[0].min() >= -1e-6


def test_unwritable_csv_is_one_line_and_nothing_on_stdout(tmp_path):
    """--csv into a missing folder: exit 2, one line on stderr, stdout empty."""
    for extra in ((), ('--json',)):
        result = _run(FIG2_PLAN, '--csv', str(tmp_path / 'no' / 'such' / 'dir.csv'), *extra)
        assert result.returncode == 2 and result.stdout == ''
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith('cspr-traj plan: error: --csv: cannot ')


def test_output_closed_early_ends_quietly():
    """Output into a reader that went away (| head): no traceback, no 'Exception ignored'."""
    process = subprocess.Popen([sys.executable, '-m', 'cspr_dynamic_traj.cli', 'plan',
                                FIG2_PLAN, '--json'], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE)
    process.stdout.close()
    _, err = process.communicate(timeout=300)
    assert process.returncode == 141, err
    assert err == b''
    head = subprocess.run(f'"{sys.executable}" -m cspr_dynamic_traj.cli plan {FIG2_PLAN} '
                          '--json | head -c 1', shell=True, cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert head.stdout == '{' and 'Traceback' not in head.stderr and head.stderr == ''
