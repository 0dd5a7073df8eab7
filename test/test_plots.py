"""cspr-traj plot and check --plot: figures of a recorded run, skipped figures, bad input."""

import math
import os
from pathlib import Path
import random
import struct
import subprocess
import sys

from cspr_dynamic_traj import plots
from cspr_dynamic_traj.bag import qos as bag_qos
from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.writer import BagWriter
from cspr_dynamic_traj.core import coefficients as co
from cspr_dynamic_traj.core.bounds import omega_regions
from cspr_dynamic_traj.core.feasibility import full_check
from cspr_dynamic_traj.core.plan import plan_sequence
from cspr_dynamic_traj.core.transitions import Options
from cspr_dynamic_traj.generator import Generator, request_from_values
from cspr_dynamic_traj.plots import runs as plot_runs
from cspr_dynamic_traj.requests import load_request
import numpy as np
import pytest
import yaml

ensure_ament_prefix_path()

ROOT = Path(__file__).resolve().parents[1]
LAB_CHECK = ROOT / 'config' / 'lab_check.yaml'
RATE = 100.0
ORIGIN_NS = 1_700_000_000_000_000_000
ELLIPSE = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
           'phase': [0.0, 1.5707963267948966, 0.6]}
NS = '/cspr'
TOPICS = {
    'setpoints': (f'{NS}/cable_setpoints', 'sensor_msgs/msg/JointState'),
    'reference': (f'{NS}/reference/position', 'geometry_msgs/msg/PointStamped'),
    'measured': (f'{NS}/joint_states', 'sensor_msgs/msg/JointState'),
    'actual': (f'{NS}/winch_simulator/end_effector', 'geometry_msgs/msg/PointStamped'),
    'status': (f'{NS}/trajectory_generator/status', 'std_msgs/msg/String'),
}
# Plan-time instants of the requests of the synthetic run.
REQUESTS = ((1.0, 'start', {**ELLIPSE, 'omega': 2.6}), (5.0, 'change_frequency',
            {'omega': 2.2}), (8.5, 'change_frequency', {'omega': 2.6}), (11.0, 'stop', {}))
JOIN = 0.3  # the recorder subscribes this long [s] after the generator started
EXPECTED = ['tensions.png', 'path3d.png', 'lengths.png', 'frequency_change_1.png',
            'frequency_change_2.png']


def _serialize(msg):
    from rclpy.serialization import serialize_message
    return serialize_message(msg)


def _joint_state(ns, rho, tau):
    from cspr_dynamic_traj.ros.messages import cable_state
    return cable_state(ns, rho, np.zeros(3), tau, 'world')


def _point(ns, p):
    from geometry_msgs.msg import PointStamped
    from cspr_dynamic_traj.ros.messages import header
    msg = PointStamped(header=header(ns, 'world'))
    msg.point.x, msg.point.y, msg.point.z = (float(x) for x in p)
    return msg


def _status(gen, t, strip=()):
    from std_msgs.msg import String
    from cspr_dynamic_traj.core.plain import plain_data
    status = plain_data(gen.status(t))
    for segment in [status['active']] + status['pending']:
        for key in strip:
            segment.pop(key, None)
    return String(data=yaml.safe_dump(status, sort_keys=False))


def write_run(path, roles=tuple(TOPICS), end=15.0, seed=5, strip=(), options=Options()):
    """
    Record a plausible run as the nodes would: a real Generator core at 100 Hz.

    The recorder joins JOIN s after the generator started and so receives its first, latched
    status late. Requests are handled at their instants, a status is published after each
    and at each phase change, and the simulated joint_states and end effector are the plan
    plus small noise.
    """
    from cspr_dynamic_traj.requests import robot_from_file
    rng = np.random.default_rng(seed)
    robot = robot_from_file(str(ROOT / 'config' / 'lab_robot.yaml'))
    gen = Generator(robot, options, ELLIPSE['center'], lead=0.0)
    latched = BagWriter(path, chunk_size=64 * 1024).__enter__()
    for role in roles:
        name, type_name = TOPICS[role]
        qos = bag_qos.latched_profile() if role == 'status' else bag_qos.make_profile()
        latched.add_topic(name, type_name, bag_qos.to_yaml([qos]))

    def put(role, msg, log_ns):
        if role in roles:
            latched.write(TOPICS[role][0], _serialize(msg), log_ns)

    put('status', _status(gen, 0.0, strip), ORIGIN_NS + round(JOIN * 1e9))
    pending = list(REQUESTS)
    phase = gen.phase(0.0)
    for k in range(int(JOIN * RATE) + 1, int(end * RATE) + 1):
        t = k / RATE
        ns = ORIGIN_NS + round(t * 1e9)
        while pending and pending[0][0] <= t:
            _, kind, values = pending.pop(0)
            assert gen.handle(kind, request_from_values(values), t).success
            put('status', _status(gen, t, strip), ns + int(rng.integers(500_000, 3_000_000)))
        s = gen.sample(t)
        lag = int(rng.integers(100_000, 400_000))  # receive delays with jitter
        put('setpoints', _joint_state(ns, s.rho[0], s.tau[0]), ns + lag)
        put('reference', _point(ns, s.p[0]), ns + lag)
        noisy_rho = s.rho[0] + rng.normal(0.0, 5e-4, 3)
        noisy_tau = s.tau[0] + rng.normal(0.0, 0.3, 3)
        put('measured', _joint_state(ns + 1_000_000, noisy_rho, noisy_tau), ns + 1_200_000)
        put('actual', _point(ns + 1_000_000, s.p[0] + rng.normal(0.0, 2e-3, 3)),
            ns + 1_200_000)
        if gen.phase(t) != phase:
            phase = gen.phase(t)
            put('status', _status(gen, t, strip),
                ns + lag + int(rng.integers(50_000, 2_000_000)))
    latched.close()
    return path


@pytest.fixture(scope='module')
def run_bag(tmp_path_factory):
    """Return a full synthetic run bag (every topic)."""
    return write_run(tmp_path_factory.mktemp('bags') / 'run')


@pytest.fixture(scope='module')
def figures(run_bag, tmp_path_factory):
    """Plot the full run once: (paths, notes, out dir)."""
    out = tmp_path_factory.mktemp('figures')
    notes = []
    return plots.plot_bag(run_bag, out, notes), notes, out


def _png_size(path):
    data = Path(path).read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n', path
    assert data[12:16] == b'IHDR'
    return struct.unpack('>II', data[16:24]), len(data)


def _cli(*args, cwd=ROOT):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, '-m', 'cspr_dynamic_traj.cli', *map(str, args)],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def _one_line_error(proc, *needles):
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith('cspr-traj plot: error: '), lines[0]
    for needle in needles:
        assert str(needle) in lines[0], lines[0]


# ---------------------------------------------------------------------------- figures

def test_every_figure_is_a_readable_png(figures):
    """A full run gives all five figures, each a PNG of a sensible size."""
    paths, notes, out = figures
    assert [Path(p).name for p in paths] == EXPECTED
    assert not [n for n in notes if 'skipped' in n], notes
    for path in paths:
        (width, height), size = _png_size(path)
        assert 600 <= width <= 2000 and 400 <= height <= 2000, (path, width, height)
        assert 30_000 < size < 3_000_000, (path, size)


def test_run_is_read_on_the_plan_timeline(run_bag):
    """Stamps map exactly to plan time (status, then grid), the timeline has every segment."""
    run = plots.read_run(run_bag)
    setpoints = run.streams['setpoints']
    assert setpoints.t[0] == pytest.approx(JOIN + 1.0 / RATE, abs=1e-9)
    assert setpoints.t[-1] == pytest.approx(15.0, abs=1e-9)
    kinds = [s['kind'] for s in run.segments]
    assert kinds == ['rest', 'start', 'hold', 'change_frequency', 'hold', 'change_frequency',
                     'hold', 'stop', 'rest']
    assert run.robot is not None and run.tension_min == 2.0
    assert run.segments[0]['duration'] == pytest.approx(1.0)
    change = run.segments[3]
    assert change['t_start'] == pytest.approx(5.0) and change['omega'] == [2.6, 2.2]
    # the rebuilt segment evaluates to the recorded reference at its midpoint
    seg = plots.segment_from_dict(change)
    mid = seg.t_start + 0.5 * seg.duration
    reference = run.streams['reference']
    k = int(np.argmin(abs(reference.t - mid)))
    np.testing.assert_allclose(seg.at(reference.t[k]).p, reference.values['position'][k],
                               atol=1e-9)


@pytest.mark.parametrize('error_ns', [-300_000, 0, 150_000, 4_000_000, 7_900_000])
def test_origin_snaps_onto_the_setpoint_grid(error_ns):
    """A late (or slightly early) origin estimate is moved onto the 10 ms grid exactly."""
    stamps = ORIGIN_NS + np.arange(30, 400, dtype=np.int64) * 10_000_000
    assert plot_runs._grid_offset(stamps, ORIGIN_NS + error_ns) == -error_ns
    jittered = stamps + np.random.default_rng(1).integers(0, 3_000_000, stamps.size)
    assert plot_runs._grid_offset(jittered, ORIGIN_NS + error_ns) == 0


def test_omega_regions_match_the_periodic_ranges():
    """At psi_ddot = 0 each Omega_i spans the cable's own range (eq. 26) squared."""
    request = load_request(str(LAB_CHECK))
    robot, ellipse = request['robot'], request['ellipse']
    ev = co.EllipseVectors(ellipse.center, tuple(ellipse.p_dc), tuple(ellipse.p_ds))
    report = full_check(robot, ellipse)
    for region, cable in zip(omega_regions(robot, ev), report['cables']):
        assert region.bounded
        x, w = region.outline()
        assert w.min() == pytest.approx(cable['omega_min'] ** 2, rel=1e-9)
        assert w.max() == pytest.approx(cable['omega_max'] ** 2, rel=1e-9)
        assert np.all(np.abs(region.value(x, w)) < 1e-6 * max(abs(region.gamma), 1.0))


def test_partial_bag_makes_what_it_can(tmp_path):
    """Without the simulator and reference topics: path3d is skipped with the reason."""
    bag = write_run(tmp_path / 'partial', roles=('setpoints', 'status'), end=7.0)
    notes = []
    paths = plots.plot_bag(bag, tmp_path / 'out', notes)
    assert [Path(p).name for p in paths] == ['tensions.png', 'lengths.png',
                                             'frequency_change_1.png']
    skipped = [n for n in notes if n.startswith('skipped')]
    assert len(skipped) == 1 and 'path3d.png' in skipped[0]
    assert '/cspr/reference/position' in skipped[0]


def test_bag_without_status_or_frequency_change(tmp_path):
    """No status: time from the first stamp, no phases, no Fig. 4 (said so)."""
    request = load_request(str(LAB_CHECK))
    plan = plan_sequence(request['robot'], request['ellipse'], 2.6,
                         [{'start': {}}, {'hold': {'periods': 1}}, {'stop': {}}])
    bag = tmp_path / 'plain'
    with BagWriter(bag) as writer:
        for role in ('setpoints', 'reference'):
            writer.add_topic(*TOPICS[role])
        t = np.arange(0.0, plan.end_time, 0.01)
        s = plan.sample(t)
        for k, tk in enumerate(t):
            ns = ORIGIN_NS + round(tk * 1e9)
            writer.write(TOPICS['setpoints'][0],
                         _serialize(_joint_state(ns, s.rho[k], s.tau[k])), ns)
            writer.write(TOPICS['reference'][0], _serialize(_point(ns, s.p[k])), ns)
    notes = []
    paths = plots.plot_bag(bag, tmp_path / 'out', notes)
    assert [Path(p).name for p in paths] == ['tensions.png', 'path3d.png', 'lengths.png']
    assert any('frequency_change' in n and 'no status' in n for n in notes), notes


def test_topics_are_found_under_another_namespace():
    """/cspr/<name> first; else the one topic ending in /<name> with the right type."""
    class Info:
        def __init__(self, type_name):
            self.type = type_name

    found = plots.find_topics({
        '/lab/cable_setpoints': Info('sensor_msgs/msg/JointState'),
        '/lab/joint_states': Info('sensor_msgs/JointState'),
        '/cspr/joint_states': Info('std_msgs/msg/String'),  # wrong type: not taken
        '/lab/trajectory_generator/status': Info('std_msgs/msg/String')})
    assert found == {'setpoints': '/lab/cable_setpoints', 'measured': '/lab/joint_states',
                     'status': '/lab/trajectory_generator/status'}


# ---------------------------------------------------------------------------- CLI

def test_cli_bag_without_any_plotted_topic(tmp_path):
    """A readable bag with none of the topics: one line listing what it has and needs."""
    from std_msgs.msg import String
    bag = tmp_path / 'other'
    with BagWriter(bag) as writer:
        writer.add_topic('/chatter', 'std_msgs/msg/String')
        writer.write('/chatter', _serialize(String(data='hi')), ORIGIN_NS)
    _one_line_error(_cli('plot', bag, '--out', tmp_path / 'o'), '/chatter',
                    '/cspr/cable_setpoints')


def test_cli_plot_prints_the_paths(run_bag, tmp_path):
    """cspr-traj plot BAG --out DIR exits 0 and prints one path per figure."""
    out = tmp_path / 'new' / 'dir'
    proc = _cli('plot', run_bag, '--out', out)
    assert proc.returncode == 0, proc.stderr
    assert [Path(p).name for p in proc.stdout.split()] == EXPECTED
    assert all((out / name).is_file() for name in EXPECTED)


def test_cli_missing_file(tmp_path):
    """A missing bag: one line naming it, status 2."""
    missing = tmp_path / 'nowhere'
    _one_line_error(_cli('plot', missing, '--out', tmp_path / 'o'), missing, 'no such file')


def test_cli_random_bytes(tmp_path):
    """Random bytes: not an MCAP file."""
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(random.Random(7).randbytes(5000))
    _one_line_error(_cli('plot', junk, '--out', tmp_path / 'o'), junk, 'not an MCAP file')


def test_cli_truncated(run_bag, tmp_path):
    """Cut inside the header, or before the first complete chunk: status 2, one line."""
    mcap = next(Path(run_bag).glob('*.mcap'))
    data = mcap.read_bytes()
    header = tmp_path / 'header.mcap'
    header.write_bytes(data[:12])
    _one_line_error(_cli('plot', header, '--out', tmp_path / 'o'), header, 'truncated')
    early = tmp_path / 'early.mcap'
    early.write_bytes(data[:400])
    _one_line_error(_cli('plot', early, '--out', tmp_path / 'o'), early,
                    'no readable messages')


def test_cli_truncated_with_data_still_plots(run_bag, tmp_path):
    """A bag cut mid-file (a killed recorder) plots its complete chunks, with a warning."""
    mcap = next(Path(run_bag).glob('*.mcap'))
    data = mcap.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(len(data) * 0.7)])
    notes = []
    paths = plots.plot_bag(cut, tmp_path / 'out', notes)
    assert 'tensions.png' in [Path(p).name for p in paths]
    assert any(n.startswith('warning:') and str(cut) in n for n in notes), notes


def test_cli_unwritable_out_dir(run_bag, tmp_path):
    """An output path under a file, or a read-only folder: error before the bag is read."""
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    # the bag is missing too: the output error must come first
    proc = _cli('plot', tmp_path / 'nowhere', '--out', blocker / 'sub')
    _one_line_error(proc, blocker / 'sub', 'cannot create output directory')
    _one_line_error(_cli('plot', run_bag, '--out', blocker), blocker, 'not a directory')
    if hasattr(os, 'geteuid') and os.geteuid() != 0:
        locked = tmp_path / 'locked'
        locked.mkdir(mode=0o500)
        _one_line_error(_cli('plot', run_bag, '--out', locked), locked, 'not writable')


def test_check_plot(tmp_path, capsys):
    """Check --plot writes the range figure after the report; a bad path is status 2."""
    from cspr_dynamic_traj import cli
    out = tmp_path / 'range.png'
    assert cli.main(['check', str(LAB_CHECK), '--plot', str(out)]) == 0
    assert 'FEASIBLE' in capsys.readouterr().out
    (width, height), size = _png_size(out)
    assert width > 600 and height > 250 and size > 15_000
    bad = tmp_path / 'missing' / 'range.png'
    assert cli.main(['check', str(LAB_CHECK), '--plot', str(bad)]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and 'does not exist' in err[0]


def test_check_plot_infeasible_and_empty_ranges(tmp_path):
    """An infeasible omega and an empty limited range are drawn, not errors."""
    request = load_request(str(LAB_CHECK))
    robot, ellipse = request['robot'], request['ellipse']
    report = full_check(robot, ellipse, 3.1)
    assert not report['feasible']
    report['limited'] = {'omega_min': None, 'omega_max': None}
    report['cables'][1] = {'cable': 2, 'omega_min': None, 'omega_max': None,
                           'degenerate': False}
    out = plots.check_plot(report, robot, ellipse, tmp_path / 'bad.png')
    assert _png_size(out)[1] > 10_000
    assert math.isfinite(report['omega_n'])


def test_the_law_drawn_is_the_law_that_ran(tmp_path):
    """The segments carry their laws: a run planned with lspb is decoded as lspb, not assumed."""
    for law in ('lspb', 'septic'):
        bag = write_run(tmp_path / law, options=Options(frequency_law=law), end=8.0)
        run = plots.read_run(bag)
        change = next(s for s in run.segments if s['kind'] == 'change_frequency')
        assert change['frequency_law'] == law
        assert plots.segment_from_dict(change).frequency_law == law


def test_a_status_without_its_law_is_not_drawn_with_a_guess(tmp_path):
    """A status segment without frequency_law: its Fig. 4 is skipped, saying which key."""
    bag = write_run(tmp_path / 'nolaw', end=8.0, strip=('frequency_law',))
    notes = []
    written = plots.plot_bag(bag, tmp_path / 'out', notes)
    assert not any('frequency_change' in str(path) for path in written)
    assert any('skipped frequency_change_1.png' in n and 'segment.frequency_law: missing' in n
               for n in notes), notes


def _trajectory_bag(path, plan, tail_offset=0.01):
    """Write a bag of cable_trajectory only; return the first points' plan times."""
    from cspr_dynamic_traj.ros import trajectory_cdr
    with BagWriter(path) as writer:
        writer.add_topic(f'{NS}/cable_trajectory', plots.JOINT_TRAJECTORY,
                         bag_qos.to_yaml([bag_qos.make_profile()]))
        starts = np.arange(0.0, plan.end_time - 0.5, 0.05)
        for t0 in starts:
            t = t0 + np.arange(51) / RATE  # 0.5 s horizon at 100 Hz
            s = plan.sample(t)
            # A "tail" of 5 points off the plan: replaced by the next message, never shown.
            tail_t = t[-1] + 0.1 * np.arange(1, 6)
            rho = np.vstack([s.rho, plan.sample(tail_t).rho + tail_offset])
            tau = np.vstack([s.tau, plan.sample(tail_t).tau])
            times = np.concatenate([t, tail_t])
            offsets = np.round((times - t0) * 1e9).astype(np.int64)
            zero = np.zeros_like(rho)
            stamp = ORIGIN_NS + round(t0 * 1e9)
            writer.write(f'{NS}/cable_trajectory', trajectory_cdr.encode(
                stamp, 'world', ['cable_1', 'cable_2', 'cable_3'], offsets, rho, zero, zero,
                tau), stamp + 2_000_000)
    return starts


def test_a_bag_of_cable_trajectory_is_plotted_as_the_command_in_force(tmp_path):
    """Without cable_setpoints, lengths and tensions come from cable_trajectory, replaced."""
    request = load_request(str(LAB_CHECK))
    plan = plan_sequence(request['robot'], request['ellipse'], 2.6,
                         [{'start': {}}, {'hold': {'periods': 1}}, {'stop': {}}])
    bag = tmp_path / 'trajectory'
    starts = _trajectory_bag(bag, plan)
    run = plots.read_run(bag)
    found, label = plots.planned_stream(run, 'position')
    assert label == 'commanded (cable_trajectory)' and found is run.streams['trajectory']
    # Time since the first stamp (no status): the first message's first point is 0.
    t = found.t
    assert abs(t[0]) < 1e-9 and np.all(np.diff(t) > 0)
    # Every point before the last message is the plan's: the off-plan tails were replaced.
    before = t < starts[-1] - 1e-9
    truth = plan.sample(t[before]).rho
    worst = float(np.max(np.abs(found.values['position'][before] - truth)))
    print(f'\n{t.size} commanded points from {starts.size} messages; largest difference '
          f'from the plan before the last message {worst:.2e} m')
    assert worst <= 1e-12
    assert t.size == 5 * (starts.size - 1) + 56  # 5 points per 50 ms, the last one whole
    notes = []
    paths = plots.plot_bag(bag, tmp_path / 'out', notes)
    assert {Path(p).name for p in paths} == {'tensions.png', 'lengths.png'}
    assert not any('tensions' in n or 'lengths' in n for n in notes), notes
    # Messages are taken in the order of their first points, whatever the recording order.
    assert plots.commanded([(np.array([5, 6]), np.ones((2, 3)), np.ones((2, 3))),
                            (np.array([1, 7]), np.zeros((2, 3)), np.zeros((2, 3)))])[0] \
        .tolist() == [1, 5, 6]
