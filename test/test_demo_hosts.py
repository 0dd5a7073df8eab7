"""
``cspr-traj demo --hosts`` (issue 13): the demo across the three test hosts.

The generator and the demo's own client run in planner, the simulator in drive, the
recorder in logger; the namespaces exist while the demo runs and are gone after it. Without
root the option is refused in one line, exit status 2.
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import time

from cspr_dynamic_traj import cli
from cspr_dynamic_traj import hosts as nethosts
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_demo_hosts_refused_without_root(monkeypatch, capsys, tmp_path):
    """Not root: one error line naming the reason, exit status 2, nothing written."""
    monkeypatch.setattr(os, 'geteuid', lambda: 1000)
    code = cli.main(['demo', '--hosts', '--short', '--out', str(tmp_path / 'demo')])
    err = capsys.readouterr().err.strip()
    print(f'\ndemo --hosts without root: exit {code}: {err}')
    assert code == 2 and len(err.splitlines()) == 1
    assert err.startswith('cspr-traj demo: error: --hosts') and 'root' in err
    assert not (tmp_path / 'demo').exists()


def _netns_inode(pid: int) -> int:
    return os.stat(f'/proc/{pid}/ns/net').st_ino


def _node_namespaces(root: int) -> dict:
    """Return {namespace name: [node module]} of the demo's node processes now."""
    names = {}
    for entry in nethosts.namespace_names():
        try:
            names[os.stat(f'/run/netns/{entry}').st_ino] = entry
        except OSError:
            pass
    found = {}
    for pid in os.listdir('/proc'):
        if pid == str(root):
            continue  # the demo itself: its client is on planner (checked apart)
        try:
            argv = Path(f'/proc/{pid}/cmdline').read_bytes().decode().split('\0')
            where = names.get(_netns_inode(int(pid)))
        except (OSError, ValueError):
            continue
        module = next((a for a in argv if a.startswith('cspr_dynamic_traj.')), None)
        if where and module and f'{nethosts.NAME_PREFIX}{root}-' in where:
            found.setdefault(where.rsplit('-', 1)[1], set()).add(module)
    return found


@pytest.mark.slow
def test_demo_hosts_runs_across_the_three_hosts(tmp_path):
    """The short demo on the test hosts: OK, each node in its host, nothing left behind."""
    ok, why = nethosts.namespaces_supported()
    if not ok:
        pytest.skip(f'test hosts need network namespaces: {why}')
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT)] + [p for p in env.get(
        'PYTHONPATH', '').split(os.pathsep) if p])
    started = time.monotonic()
    proc = subprocess.Popen([sys.executable, '-m', 'cspr_dynamic_traj.cli', 'demo', '--hosts',
                             '--short', '--out', str(tmp_path / 'demo')], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=nethosts.die_with_parent)
    placed: dict = {}
    try:
        deadline = time.monotonic() + 120
        while sum(len(v) for v in placed.values()) < 3 and proc.poll() is None:
            assert time.monotonic() < deadline, 'the demo never ran its nodes on the hosts'
            for host, modules in _node_namespaces(proc.pid).items():
                placed.setdefault(host, set()).update(modules)
            time.sleep(0.1)
        client_on = [n for n in nethosts.namespace_names() if os.path.exists(f'/run/netns/{n}')
                     and os.stat(f'/run/netns/{n}').st_ino == _netns_inode(proc.pid)]
        output, _ = proc.communicate(timeout=400)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    seconds = time.monotonic() - started
    left = [n for n in nethosts.namespace_names() if n.startswith(
        f'{nethosts.NAME_PREFIX}{proc.pid}-')]
    verdict = [line for line in output.splitlines() if line.startswith('demo: ')][-1]
    print(f'\ndemo --hosts --short: exit {proc.returncode} in {seconds:.0f} s ({verdict}); '
          f'nodes by host: {json.dumps({h: sorted(m) for h, m in placed.items()})}; the '
          f"demo's client in {client_on}; left behind: {left}, root veths "
          f'{nethosts.root_veths()}')
    assert proc.returncode == 0 and verdict.startswith('demo: OK'), output[-3000:]
    assert placed == {'planner': {'cspr_dynamic_traj.ros.trajectory_generator'},
                      'drive': {'cspr_dynamic_traj.ros.winch_simulator'},
                      'logger': {'cspr_dynamic_traj.cli'}}, placed
    assert len(client_on) == 1 and client_on[0].endswith('-planner')
    assert not left and not nethosts.root_veths()
