"""cspr-traj check: reports, JSON, exit codes and one-line errors on bad input."""

import json
import math
import os
import subprocess
import sys

from conftest import cli_in_process
from cspr_dynamic_traj.report import fmt, to_json
import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config')


def _run(*args, cwd=None):
    return subprocess.run([sys.executable, '-m', 'cspr_dynamic_traj.cli', *args],
                          capture_output=True, text=True, cwd=cwd or ROOT, timeout=120)


def _check(tmp_path, text: str, *flags: str, name: str = 'r.yaml', process: bool = True):
    """Write ``text`` as a request file; run ``cspr-traj check`` on it (or in-process)."""
    request = tmp_path / name
    request.write_text(text)
    return (_run if process else cli_in_process)('check', str(request), *flags)


def test_fig2_json():
    """The shipped Fig. 2 example is feasible at omega = 2 with the expected range."""
    out = _run('check', os.path.join(CONFIG, 'fig2_check.yaml'), '--json')
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report['feasible'] is True
    assert report['omega_n'] == pytest.approx(2.2147, abs=1e-4)
    assert report['omega_min'] == pytest.approx(1.366, abs=5e-4)
    assert report['omega_max'] == pytest.approx(2.713, abs=5e-4)
    assert report['reasons'] == []


def test_readable_report_and_infeasible_exit(tmp_path):
    """Without --json a readable report; an omega outside the range exits 1 with numbers."""
    out = _check(tmp_path, f'robot: {os.path.join(CONFIG, "fig2_robot.yaml")}\n'
                           'ellipse: {center: [-1, 1, -2], semi_axes: [1.2, 1.2], '
                           'normal: [1, 2, -3]}\nomega: 3.1\n')
    assert out.returncode == 1
    assert 'INFEASIBLE' in out.stdout
    assert 'omega 3.1 rad/s is outside the admissible range [1.36593, 2.71304] rad/s' in out.stdout


def test_issue_example_inline_robot(tmp_path):
    """The issue's inline example request parses and reports null omega_min when undefined."""
    out = _check(tmp_path, 'robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], mass: 1.0, '
                           'gravity: 9.81}\nellipse: {center: [-1, 1, -2], amplitude: [0.5, 0.4, '
                           '0.3], phase: [0.0, 1.2, 2.0]}\nomega: 2.0\n', '--json')
    report = json.loads(out.stdout)
    assert out.returncode == (0 if report['feasible'] else 1)
    assert set(report) >= {'feasible', 'omega_n', 'omega_min', 'omega_max', 'reasons'}


@pytest.mark.parametrize('text, needle', [
    ('robot: {anchors: [[0, 0, 0], [1, 1, 1], [2, 2, 2]]}\n'
     'ellipse: {center: [0, 0, -1], amplitude: [1, 0, 0], phase: [0, 0, 0]}', 'collinear'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], mass: -1}\n'
     'ellipse: {center: [0, 0, -1], amplitude: [1, 0, 0], phase: [0, 0, 0]}', 'robot.mass'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], gravity: .nan}\n'
     'ellipse: {center: [0, 0, -1], amplitude: [1, 0, 0], phase: [0, 0, 0]}', 'robot.gravity'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\n'
     'ellipse: {center: [0, 0, .inf], amplitude: [1, 0, 0], phase: [0, 0, 0]}', 'center'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\n'
     'ellipse: {center: [0, 0], amplitude: [1, 0, 0], phase: [0, 0, 0]}', 'ellipse.center'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\n'
     'ellipse: {center: [0, 0, -1], amplitude: [0, 0, 0], phase: [0, 0, 0]}', 'amplitude'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\n'
     'ellipse: {center: [0, 0, -1], phase: [0, 0, 0]}', 'ellipse.amplitude: missing'),
    ('ellipse: {center: [0, 0, -1], amplitude: [1, 0, 0], phase: [0, 0, 0]}', 'robot: missing'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\n'
     'ellipse: {center: [0, 0, -1], amplitude: [1, 0, 0], phase: [0, 0, 0]}\nomega: -2',
     'omega'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\n'
     'ellipse: {center: [0, 0, -1], amplitude: [1, 0, 0], phase: [0, 0, 0]}\nspeed: 2',
     'speed: unknown key'),
    ('robot: [1, 2\n', 'malformed YAML'),
    ('- just\n- a list\n', 'top level'),
    ('robot: missing_robot_file.yaml\n'
     'ellipse: {center: [0, 0, -1], amplitude: [1, 0, 0], phase: [0, 0, 0]}', 'no such file'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\n'
     'ellipse: {center: [-1, 1, -2], amplitude: [1, 0, 0], phase: [0, 0, 0]}\nomega: 1e200',
     'omega: got 1e+200 rad/s, above the physical bound 10000 rad/s'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\n'
     "ellipse: {center: [-1, 1, -2], amplitude: [1, 0, 0], phase: [0, 0, 0]}\nomega: '2'",
     "omega: got '2'"),
    ("robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], mass: '2'}\n"
     'ellipse: {center: [-1, 1, -2], amplitude: [1, 0, 0], phase: [0, 0, 0]}', 'robot.mass'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\n'
     "ellipse: {center: [-1, '1', -2], amplitude: [1, 0, 0], phase: [0, 0, 0]}",
     'ellipse.center'),
    ("robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], accel_max: '9'}\n"
     'ellipse: {center: [-1, 1, -2], amplitude: [1, 0, 0], phase: [0, 0, 0]}',
     'robot.accel_max'),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\n'
     'ellipse: {center: [-1, 1, -2], amplitude: [1, 0, 0], phase: [0, 0, 0]}\nomega: 2\n'
     'omega: 3', "duplicate key 'omega' at line 4"),
    ('robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], mass: 1, mass: 2}\n'
     'ellipse: {center: [-1, 1, -2], amplitude: [1, 0, 0], phase: [0, 0, 0]}',
     "duplicate key 'mass'"),
])
def test_bad_input_exit_2_one_line(tmp_path, text, needle):
    """Every malformed request: exit status 2, one line naming the field, no traceback."""
    # The first case as a real process, the others in-process.
    out = _check(tmp_path, text, name='bad.yaml', process=needle == 'collinear')
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert needle in out.stderr
    assert 'Traceback' not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_centre_above_anchors_is_infeasible_with_reason(tmp_path):
    """A centre above the anchor plane is well-formed but infeasible: exit 1 and why."""
    out = _check(tmp_path, 'robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\n'
                           'ellipse: {center: [-1, 1, 1], amplitude: [0.2, 0, 0], '
                           'phase: [0, 0, 0]}\n', '--json')
    assert out.returncode == 1
    report = json.loads(out.stdout)
    assert report['omega_n'] is None
    assert {r['condition'] for r in report['reasons']} >= {'plane', 'static_workspace'}


def test_missing_request_file():
    """A missing request file: exit 2 naming it."""
    out = _run('check', '/nonexistent/request.yaml')
    assert out.returncode == 2
    assert '/nonexistent/request.yaml: no such file' in out.stderr


def test_exponent_without_a_dot_is_a_number(tmp_path):
    """1e-3 and 2e0 are numbers (YAML 1.2), as a user writes them."""
    out = _check(tmp_path, 'robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]], '
                           'tension_max: 1e3}\nellipse: {center: [-1, 1, -2], semi_axes: [1.2, '
                           '1.2], normal: [1, 2, -3]}\nomega: 2e0\n', '--json')
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)['omega'] == 2.0


def test_unbounded_range_end_is_the_string_inf(tmp_path):
    """A degenerate cable (eq. 28) has no upper end: JSON "inf", never null."""
    anchors = np.array([[2.0, 1.0, 0.0], [-3.0, -2.0, 0.0], [-1.0, 3.0, 0.0]])
    center = np.array([-1.0, 1.0, -2.0])
    u, v = anchors[1] - center, anchors[2] - center
    p_dc, p_ds = 0.3 * u / np.linalg.norm(u), 0.25 * v / np.linalg.norm(v)
    amplitude, phase = np.hypot(p_dc, p_ds), np.arctan2(p_ds, p_dc)
    out = _check(tmp_path, f'robot: {{anchors: {anchors.tolist()}}}\nellipse: {{center: '
                           f'{center.tolist()}, amplitude: {amplitude.tolist()}, phase: '
                           f'{phase.tolist()}}}\n', '--json')
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report['cables'][0]['degenerate'] is True
    assert report['cables'][0]['omega_max'] == 'inf'
    assert isinstance(report['omega_max'], float)
    assert 'inf' in _run('check', str(tmp_path / 'r.yaml')).stdout


def test_tangent_ellipse_is_infeasible(tmp_path):
    """A vertical circle touching the anchor plane: exit 1, the reason says it touches."""
    out = _check(tmp_path, 'robot: {anchors: [[2, 1, 0], [-3, -2, 0], [-1, 3, 0]]}\nellipse: '
                           '{center: [-1, 1, -0.3], semi_axes: [0.3, 0.3], normal: [1, 0, 0]}\n'
                           'omega: 2.0\n', '--json')
    assert out.returncode == 1
    report = json.loads(out.stdout)
    assert report['below_plane'] is False
    assert 'touches the anchor plane' in report['reasons'][0]['message']


def test_no_number_prints_with_more_than_17_digits():
    """Every number prints with 17 significant digits at most (fmt, to_json); inf is 'inf'."""
    for value in (1e200, -3.5e40, 123456789012.5, 2.0 ** 80, 0.1):
        text = fmt(value, 'N')
        digits = [c for c in text.split()[0].split('e')[0] if c.isdigit()]
        assert len(digits) <= 17, text
    assert fmt(math.inf) == 'inf' and fmt(-math.inf, 's') == '-inf s'
    assert fmt(None) == 'undefined'
    data = json.loads(to_json({'big': 10 ** 200, 'inf': math.inf, 'nan': math.nan,
                               'small': 7, 'flag': True}))
    assert data == {'big': 1e200, 'inf': 'inf', 'nan': None, 'small': 7, 'flag': True}
