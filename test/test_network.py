"""
Network hygiene (issue 6 section 3): the demo's DDS traffic stays on the loopback.

``cspr-traj demo --short`` runs under ``strace -f -e trace=network``: every destination of a
sendto, sendmsg, sendmmsg or connect must be loopback (127.0.0.0/8, ::1, ::ffff:127.x.y.z)
or a local socket family (AF_UNIX, AF_NETLINK). The demo is started with discovery OFF and
no ROS_DOMAIN_ID, so what its node processes run with (read from /proc/<pid>/environ while
they run) is what the demo itself set: LOCALHOST and a domain id of its own. OFF keeps this
test from sending anything off the machine even if the demo forgot to set LOCALHOST.
"""

import ipaddress
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import time
from typing import Dict, List, Optional, Tuple

from cspr_dynamic_traj import demo
import pytest

ROOT = Path(__file__).resolve().parents[1]
SENDS = ('sendto', 'sendmsg', 'sendmmsg', 'connect')
NODES = {'simulator': 'cspr_dynamic_traj.ros.winch_simulator',
         'generator': 'cspr_dynamic_traj.ros.trajectory_generator',
         'recorder': 'record'}
CALL = re.compile(r'^(?:\[pid\s+)?(\d+)\]?\s+(\w+)\(')
FAMILY = re.compile(r'sa_family=(AF_\w+)')
IPV4 = re.compile(r'inet_addr\("([^"]+)"\)')
IPV6 = re.compile(r'inet_pton\(AF_INET6,\s*"([^"]+)"')
LOCAL_FAMILIES = {'AF_UNIX', 'AF_LOCAL', 'AF_NETLINK', 'AF_UNSPEC'}


def is_local(address: str) -> bool:
    """Return whether an IPv4 or IPv6 address is on the loopback (v4-mapped included)."""
    ip = ipaddress.ip_address(address)
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def destinations(line: str) -> List[Tuple[str, Optional[str]]]:
    """Return (family, address) of every socket address in one strace line."""
    found = []
    for match in FAMILY.finditer(line):
        family = match.group(1)
        rest = line[match.end():]
        nxt = FAMILY.search(rest)
        rest = rest[:nxt.start()] if nxt else rest
        pattern = {'AF_INET': IPV4, 'AF_INET6': IPV6}.get(family)
        address = pattern.search(rest) if pattern else None
        found.append((family, address.group(1) if address else None))
    return found


def offending(trace: str) -> Tuple[List[str], Dict[str, int]]:
    """Return the calls that reach outside the machine, and a count of the local ones."""
    bad, counts = [], {}
    for line in trace.splitlines():
        call = CALL.match(line)
        if not call or call.group(2) not in SENDS:
            continue
        for family, address in destinations(line):
            if family in LOCAL_FAMILIES:
                ok = True
            elif family in ('AF_INET', 'AF_INET6') and address is not None:
                ok = is_local(address)
            else:
                ok = False  # another family, or an address strace did not print
            key = f'{call.group(2)} {family} {address or ""}'.strip()
            if ok:
                counts[key] = counts.get(key, 0) + 1
            else:
                bad.append(line[:300])
    return bad, counts


def test_parser_tells_local_from_outside():
    """The parser on strace's own formats: loopback passes, LAN and multicast fail."""
    trace = '\n'.join([
        '101 sendto(7, "RTPS", 44, 0, {sa_family=AF_INET, sin_port=htons(7400), '
        'sin_addr=inet_addr("127.0.0.1")}, 16) = 44',
        '101 sendmsg(9, {msg_name={sa_family=AF_INET6, sin6_port=htons(7412), '
        'sin6_flowinfo=htonl(0), inet_pton(AF_INET6, "::1", &sin6_addr), sin6_scope_id=0}, '
        'msg_namelen=28, msg_iov=[{iov_base="RTPS", iov_len=4}], msg_iovlen=1}, 0) = 4',
        '[pid 102] connect(5, {sa_family=AF_INET6, sin6_port=htons(0), inet_pton(AF_INET6, '
        '"::ffff:127.0.0.53", &sin6_addr)}, 28) = 0',
        '103 connect(3, {sa_family=AF_UNIX, sun_path="/run/nscd/socket"}, 110) = -1 ENOENT',
        '103 sendto(4, [{nlmsg_len=20, nlmsg_type=RTM_GETADDR}], 20, 0, {sa_family=AF_NETLINK, '
        'nl_pid=0, nl_groups=00000000}, 12) = 20',
        '104 sendto(7, "RTPS", 44, 0, {sa_family=AF_INET, sin_port=htons(7400), '
        'sin_addr=inet_addr("239.255.0.1")}, 16) = 44',
        '104 connect(8, {sa_family=AF_INET, sin_port=htons(53), '
        'sin_addr=inet_addr("10.0.0.2")}, 16) = 0',
        '104 sendmsg(9, {msg_name={sa_family=AF_INET6, sin6_port=htons(7412), '
        'inet_pton(AF_INET6, "fe80::1", &sin6_addr)}, msg_namelen=28}, 0) = 4',
        '105 sendto(7, "x", 1, 0, NULL, 0) = 1',
        '105 bind(7, {sa_family=AF_INET, sin_port=htons(0), sin_addr=inet_addr("0.0.0.0")}, 16)',
    ])
    bad, counts = offending(trace)
    assert [b.split()[0] for b in bad] == ['104', '104', '104']
    assert sum(counts.values()) == 5
    assert is_local('127.255.0.9') and is_local('::ffff:127.0.0.1') and not is_local('::')


def _descendants(root: int) -> List[int]:
    children: Dict[int, List[int]] = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as stat:
                ppid = int(stat.read().rsplit(')', 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [root]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _node_environments(root: int) -> Dict[str, dict]:
    found = {}
    for pid in _descendants(root):
        try:
            with open(f'/proc/{pid}/cmdline', 'rb') as cmd:
                argv = cmd.read().decode(errors='replace').split('\0')
            with open(f'/proc/{pid}/environ', 'rb') as env:
                pairs = env.read().decode(errors='replace').split('\0')
        except OSError:
            continue
        for name, marker in NODES.items():
            if marker in argv and '-c' not in argv:
                found[name] = dict(p.split('=', 1) for p in pairs if '=' in p)
    return found


@pytest.mark.slow
def test_demo_sends_nothing_off_the_loopback(tmp_path):
    """The short demo under strace: loopback only; its nodes ran LOCALHOST, its own domain."""
    strace = shutil.which('strace')
    assert strace, 'strace is missing: .ci/run installs it (apt-get install strace)'
    trace_file = tmp_path / 'demo.strace'
    env = {k: v for k, v in os.environ.items()
           if k not in ('ROS_DOMAIN_ID', 'ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY')}
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'OFF'
    env['PYTHONPATH'] = os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p])
    started = time.monotonic()
    proc = subprocess.Popen(
        [strace, '-f', '-qq', '--seccomp-bpf', '-e', 'trace=network', '-o', str(trace_file),
         sys.executable, '-m', 'cspr_dynamic_traj.cli', 'demo', '--short', '--out',
         str(tmp_path / 'demo')], cwd=ROOT, env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    environments: Dict[str, dict] = {}
    try:
        deadline = time.monotonic() + 120
        while len(environments) < len(NODES) and proc.poll() is None:
            assert time.monotonic() < deadline, "the demo's node processes never all ran"
            environments.update(_node_environments(proc.pid))
            time.sleep(0.05)
        output, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    seconds = time.monotonic() - started
    assert set(environments) == set(NODES), output[-2000:]
    domains = {name: env.get('ROS_DOMAIN_ID') for name, env in environments.items()}
    for name, node_env in environments.items():
        assert node_env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST', (name, node_env)
    assert len(set(domains.values())) == 1 and 0 <= int(domains['generator']) <= 101, domains
    verdict = [line for line in output.splitlines() if line.startswith('demo: ')][-1]
    assert verdict.startswith(('demo: OK', 'demo: FAILED')), output[-2000:]
    bad, counts = offending(trace_file.read_text(errors='replace'))
    print(f'\nnetwork: demo under strace in {seconds:.0f} s ({verdict}); node environments: '
          f'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, ROS_DOMAIN_ID={domains["generator"]} '
          f'(chosen by the demo) in {", ".join(sorted(environments))}; local calls: '
          f'{dict(sorted(counts.items()))}; outside the loopback: {len(bad)}')
    assert sum(n for k, n in counts.items() if 'AF_INET' in k) > 100, counts
    assert not bad, '\n'.join(bad[:20])


def test_demo_clears_static_peers(monkeypatch):
    """The demo's own environment set-up: LOCALHOST, a domain, and no ROS_STATIC_PEERS."""
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    monkeypatch.setenv('ROS_STATIC_PEERS', '192.0.2.7;robot.example')
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    demo._localhost_only()
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 1 <= int(os.environ['ROS_DOMAIN_ID']) <= 101
    # LOCALHOST still contacts static peers: they would take the demo off the machine.
    assert 'ROS_STATIC_PEERS' not in os.environ


def test_test_and_ci_environment_is_localhost_only():
    """conftest.py and .ci/run: the test processes run LOCALHOST on a domain of the run's own."""
    assert os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'
    assert 0 <= int(os.environ['ROS_DOMAIN_ID']) <= 101
    ci = (ROOT / '.ci' / 'run').read_text()
    assert 'export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in ci
    assert 'export ROS_DOMAIN_ID=' in ci
