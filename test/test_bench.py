"""cspr-traj bench --quick --json: the report's structure, every figure positive and finite."""

import json
import math
import os
import subprocess
import sys

from cspr_dynamic_traj.bench.sections import KINDS, SECTIONS
import pytest

# `cspr-traj bench --quick`: the node pairs of the stream and fault sections, real processes.
pytestmark = pytest.mark.slow

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope='module')
def bench():
    """Run the quick benchmark once for every test of this module."""
    out = subprocess.run([sys.executable, '-m', 'cspr_dynamic_traj.cli', 'bench', '--quick',
                          '--json'], capture_output=True, text=True, cwd=ROOT, timeout=600)
    # Exit 1 only says that a target failed: timing targets are not asserted here.
    assert out.returncode in (0, 1), out.stderr
    assert 'Traceback' not in out.stderr, out.stderr
    return out.returncode, json.loads(out.stdout)


def _positive(value, name):
    assert isinstance(value, (int, float)) and not isinstance(value, bool), (name, value)
    assert math.isfinite(value) and value > 0.0, (name, value)


def _spread(value, name):
    assert set(value) >= {'min', 'median', 'max', 'count'}, name
    for key in ('min', 'median', 'max'):
        _positive(value[key], f'{name}.{key}')
    assert value['min'] <= value['median'] <= value['max'], (name, value)
    assert value['count'] >= 1, name


def test_top_level(bench):
    """One JSON object with the environment, every section and a verdict per target."""
    rc, report = bench
    assert report['quick'] is True
    assert report['command'] == 'cspr-traj bench --quick --json'
    assert list(report['sections']) == [name for name, _ in SECTIONS]
    assert report['environment']['python'] and report['environment']['numpy']
    _positive(report['elapsed_s'], 'elapsed_s')
    names = [t['name'] for t in report['targets']]
    assert len(names) == len(set(names)) >= 4 + len(KINDS)
    for target in report['targets']:
        assert target['section'] in report['sections']
        assert target['op'] in ('<=', '>=') and target['unit']
        if target['unit'] == 'count':  # events that must not happen: 0 is the target
            assert target['value'] >= 0 and target['limit'] == 0, target
        else:
            _positive(target['value'], target['name'])
            _positive(target['limit'], target['name'])
        assert isinstance(target['pass'], bool)
        expected = (target['value'] <= target['limit'] if target['op'] == '<='
                    else target['value'] >= target['limit'])
        assert target['pass'] == expected, target
    assert report['all_pass'] == all(t['pass'] for t in report['targets'])
    assert rc == (0 if report['all_pass'] else 1)


def test_core_figures(bench):
    """Check time, batch throughput with its chunk, the brute force and its accuracy."""
    core = bench[1]['sections']['core']
    check = core['check_periodic']
    _positive(check['fig2']['median_us'], 'fig2.median_us')
    _positive(check['random']['median_us'], 'random.median_us')
    _spread(check['random']['per_case_us'], 'random.per_case_us')
    assert sum(check['random']['outcomes'].values()) == check['random']['cases'] > 0
    batch = core['batch']
    assert batch['ellipses'] == 1_000_000
    assert isinstance(batch['chunk'], int) and batch['chunk'] > 0
    _positive(batch['median_per_s'], 'batch.median_per_s')
    assert 0.0 < batch['feasible_fraction'] < 1.0
    brute = core['brute_force']
    assert brute['samples'] == 1000 and brute['method'] in brute['fig2_us']
    for method, value in brute['fig2_us'].items():
        _positive(value, f'brute.{method}')
    for key in ('fig2_median_us', 'fig2_ratio', 'over_batch'):
        _positive(brute[key], f'brute.{key}')
    _spread(brute['random']['ratio'], 'brute.random.ratio')
    # Accuracy, not speed: 1000 samples find the range ends to well under 1e-3.
    error = brute['fig2_rel_error_max']
    assert math.isfinite(error) and 0.0 <= error < 1e-3
    assert 0.0 <= brute['random']['rel_error']['max'] < 1e-3


def test_transition_figures(bench):
    """Each kind: planning time, bound alone, bound/exact, chosen/exact, margin held; stop tail."""
    section = bench[1]['sections']['transitions']
    assert section['cases'] >= 2 and section['labels'][0] == 'fig2'
    assert list(section['kinds']) == list(KINDS)
    assert section['tension_margin'] == 0.5 and section['duration_tolerance'] == 0.1
    for kind, figures in section['kinds'].items():
        _spread(figures['chosen_over_exact'], f'{kind}.chosen_over_exact')
        assert figures['chosen_over_exact']['min'] >= 1.0
        held, required = figures['margin_held_n'], figures['margin_required_n']
        _spread(held, f'{kind}.margin_held_n')
        assert held['min'] >= required['min'] - 1e-9 and required['max'] <= 0.5
        _positive(figures['plan_median_ms'], f'{kind}.plan_median_ms')
        _positive(figures['plan_fastest_ms'], f'{kind}.plan_fastest_ms')
        _spread(figures['plan_per_case_ms'], f'{kind}.plan_per_case_ms')
        _positive(figures['bound_median_us'], f'{kind}.bound_median_us')
        _spread(figures['bound_per_case_us'], f'{kind}.bound_per_case_us')
        _spread(figures['exact_s'], f'{kind}.exact_s')
        _spread(figures['bound_over_exact'], f'{kind}.bound_over_exact')
        assert figures['infinite_bounds'] >= 0
    tail = section['stop_tail']
    _positive(tail['median_ms'], 'stop_tail.median_ms')
    _spread(tail['per_call_ms'], 'stop_tail.per_call_ms')
    assert tail['calls'] >= section['cases'] and tail['through_frequency_change'] >= 0


def test_stream_figures(bench):
    """The stream section: its runs, the machine's sleep-loop floor and the lockstep RTF."""
    _, report = bench
    stream = report['sections']['stream']
    if 'skipped' in stream:
        pytest.fail(f'the stream section was skipped: {stream["skipped"]}')
    assert stream['runs'] and all(run['periods'] > 0 for run in stream['runs'])
    floor = stream['sleep_loop_floor']
    assert [f['priority'] for f in floor][0] == 0 and len(floor) == 2
    for item in floor:
        assert item['periods'] > 0 and 0.0 < item['on_time_percent'] <= 100.0
        assert item['worst_ms'] >= 0.0
    lockstep = stream['lockstep']
    assert lockstep['executor'] in ('events', 'single')
    _positive(lockstep['rtf_median'], 'lockstep.rtf_median')


def test_faults_figures(bench):
    """The faults section: both paths under the paused generator, its targets, the costs."""
    _, report = bench
    faults = report['sections']['faults']
    if 'skipped' in faults:
        pytest.fail(f'the faults section was skipped: {faults["skipped"]}')
    assert faults['rate_hz'] == 1000.0 and faults['pause_s'] == 0.3 and faults['every_s'] == 3.0
    assert list(faults['runs']) == ['cable_trajectory', 'cable_setpoints']
    for path, run in faults['runs'].items():
        assert run['path'] == path
        # --quick: a 12 s window holds 3 pauses of 0.3 s, none long enough to lapse.
        assert run['pauses'] == int((faults['window_s'] - faults['pause_s']) // 3.0)
        assert 0.9 * 0.3 * run['pauses'] <= run['paused_s'] <= 0.3 * run['pauses'] + 0.5
        assert run['wall_s'] >= faults['window_s']
        for key in ('generator_cpu_percent', 'simulator_cpu_percent', 'max_tracking_error_m'):
            _positive(run[key], f'{path}.{key}')
        assert run['slack_events'] >= 0 and run['watchdog_trips'] >= 0
        other = {'cable_trajectory': 'cable_setpoints', 'cable_setpoints': 'cable_trajectory'}
        assert list(run['other_topic_rate_hz']) == [other[path]]
        _positive(run['other_topic_rate_hz'][other[path]], f'{path}.other_topic_rate_hz')
    trajectory = faults['runs']['cable_trajectory']
    assert trajectory['starved_periods'] >= 0 and trajectory['max_physics_lag_s'] >= 0
    # Strict JSON: no follower on the setpoint path, so no starved periods (nan -> null).
    assert faults['runs']['cable_setpoints']['starved_periods'] is None
    names = {t['name']: t for t in report['targets'] if t['section'] == 'faults'}
    assert set(names) == {'faults_starved_periods', 'faults_slack_events',
                          'faults_tracking_error_mm', 'faults_generator_cpu_percent'}
    assert names['faults_slack_events']['value'] == trajectory['slack_events']
    costs = faults['costs']
    for key in ('stop_planning_ms', 'tail_ms', 'build_ms', 'encode_ms', 'publish_ms',
                'message_ms', 'points_median'):
        _positive(costs[key], f'costs.{key}')
    assert costs['message_ms'] >= costs['build_ms']
