"""The demo, end to end (short holds): every step accepted, no slack, the bag and plots."""

import os
import subprocess
import sys

from cspr_dynamic_traj.bag.reader import open_bag

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_demo_short_runs_clean(tmp_path):
    """cspr-traj demo --short exits 0, prints the table, writes the bag and every plot."""
    out = tmp_path / 'demo'
    env = dict(os.environ)
    proc = subprocess.run([sys.executable, '-m', 'cspr_dynamic_traj.cli', 'demo', '--short',
                           '--out', str(out)], capture_output=True, text=True, cwd=ROOT,
                          env=env, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    text = proc.stdout
    for kind in ('start', 'change_frequency', 'move_center', 'stop'):
        assert f'demo: {kind}: accepted' in text
    assert 'plan min N' in text and 'sim min N' in text
    assert 'demo: OK' in text
    assert (out / 'bag' / 'metadata.yaml').is_file()
    with open_bag(out / 'bag') as bag:
        topics = bag.topics
        assert topics['/cspr/cable_setpoints'].count > 1000
        assert topics['/cspr/joint_states'].count > 1000
        assert '/cspr/trajectory_generator/status' in topics
    names = {p.name for p in (out / 'plots').iterdir()}
    assert {'tensions.png', 'path3d.png', 'lengths.png'} <= names
    assert {f'frequency_change_{n}.png' for n in (1, 2, 3)} <= names


def test_demo_refuses_an_unwritable_output(tmp_path):
    """An output folder that cannot be written: exit 2 before anything runs."""
    blocker = tmp_path / 'file'
    blocker.write_text('not a folder')
    proc = subprocess.run([sys.executable, '-m', 'cspr_dynamic_traj.cli', 'demo', '--out',
                           str(blocker / 'sub')], capture_output=True, text=True, cwd=ROOT,
                          timeout=60)
    assert proc.returncode == 2
    assert '--out' in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
