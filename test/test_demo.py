"""The demo, end to end (short holds): every step accepted, no slack, the bag and plots."""

import os
import re
import subprocess
import sys

from cspr_dynamic_traj.bag.reader import open_bag
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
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
        assert topics['/cspr/cable_trajectory'].count > 100  # 20 Hz over the run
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


@pytest.mark.slow
def test_demo_faults_short_runs_through_the_faults(tmp_path):
    """
    The wall-clock demo (--faults --short): a 0.3 s and a 2 s pause and a kill, no slack.

    Exit 0 only without slack; the fault table has its three rows, each with 0 slack
    events; the 0.3 s pause leaves the robot moving on, the 2 s pause and the kill at rest
    at the centre.
    """
    for attempt in range(1, 4):
        out = tmp_path / f'faults_{attempt}'
        proc = subprocess.run([sys.executable, '-m', 'cspr_dynamic_traj.cli', 'demo',
                               '--faults', '--short', '--out', str(out)], capture_output=True,
                              text=True, cwd=ROOT, timeout=300)
        print(proc.stdout[-4000:])
        stall = _host_stall(out)
        if proc.returncode == 0 or not stall:
            break
        # A host that froze every process (the simulator's joint states stopped too)
        # stretched the 0.3 s pause past the horizon: a lapse, as the rule says, so the
        # demo's next step is refused. That is the machine, not this fault: again.
        print(f'attempt {attempt}: {stall}; again')
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    table = proc.stdout.split('faults (wall clock, the drive on cable_trajectory):')[1]
    rows = {}
    for fault in ('SIGSTOP 0.3 s mid-ellipse', 'SIGSTOP 2 s mid-ellipse',
                  'SIGKILL mid-ellipse'):
        line = next(x for x in table.splitlines() if x.startswith(fault))
        rows[fault] = line
        slack = int(re.split(r'\s{2,}', line)[2])
        assert slack == 0, line
    assert 'moving at' in rows['SIGSTOP 0.3 s mid-ellipse']
    for fault in ('SIGSTOP 2 s mid-ellipse', 'SIGKILL mid-ellipse'):
        distance = float(re.search(r'at rest, ([0-9.]+) mm from the centre', rows[fault])[1])
        assert distance <= 1.0, rows[fault]
    assert 'demo: OK' in proc.stdout
    with open_bag(out / 'bag') as bag:
        assert bag.topics['/cspr/cable_trajectory'].count > 100


def _host_stall(out) -> str:
    """Return the stall that lapsed the 0.3 s pause, if the whole host froze; else ''."""
    try:
        generator = (out / 'generator.log').read_text()
        recorder = (out / 'recorder.log').read_text()
    except OSError:
        return ''
    lapse = re.search(r'the stream lapsed: nothing went out from t = ([0-9.]+) s to '
                      r'([0-9.]+) s', generator)
    frozen = re.search(r'gap on /cspr/joint_states: ([0-9.]+) s without messages', recorder)
    if lapse is None or frozen is None or float(frozen[1]) < 0.5:
        return ''
    return (f'the generator sent nothing for {float(lapse[2]) - float(lapse[1]):.3f} s and '
            f'the simulator published no joint states for {frozen[1]} s (a host stall)')
