"""
Three test hosts on one machine: Linux network namespaces planner, drive, logger.

Each pair of hosts has a veth link of its own (a point-to-point pair, one end in each
namespace, created there directly: no end ever exists in the root namespace), so a test can
cut planner-drive while drive-logger stays up, and the counters of one veth end count the
traffic of exactly one pair. A bridge in a fourth namespace would give every host a single
port: taking a port down cuts that host from both others, so "planner-drive down, drive-logger
up" would need packet filters instead of a link, and its counters would mix two peers.

Addresses: link a-b is 10.213.<ab>.0/24 with host numbers planner 1, drive 2, logger 3 (the
drive is 10.213.12.2 towards the planner and 10.213.23.2 towards the logger). They exist only
inside the namespaces, which have no other interface and no route elsewhere (IPv6 is off in
them, so not even a link-local address): nothing sent inside can leave them.

ARP: taking a link down flushes its neighbour entries, so the first datagram after it comes
back waits for ARP, and an ARP request that goes unanswered is retried after
``retrans_time_ms``, 1 s by default. Measured with 0.3 s cuts of planner-drive: in 5 of 10
nothing crossed for a further second, and with the 1 s lease 2 of 8 dropped the peers (no
announcement crossed either): the kernel's retry, not the outage. The hosts retry after
``ARP_RETRY_MS`` instead (msg_docs/deployment.md recommends the same on a robot's network).

Namespaces are named ``cspr-h<pid>-<run>-<host>`` after the process that made them, so a
sweep (``sweep_leftovers``) removes those of a killed earlier run (its pid is gone) and never
those of a run going on beside it. Every process started with ``Hosts.popen`` runs under
``ip netns exec`` with PR_SET_PDEATHSIG (it dies with the test process) and is killed by
``Hosts.destroy`` together with anything else left in the namespaces.
"""

from contextlib import contextmanager
import ctypes
import json
import os
from pathlib import Path
import re
import secrets
import shutil
import signal
import subprocess
import time
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

HOSTS = ('planner', 'drive', 'logger')
NUMBER = {'planner': 1, 'drive': 2, 'logger': 3}
LINKS = (('planner', 'drive'), ('drive', 'logger'), ('planner', 'logger'))
NAME_PREFIX = 'cspr-h'
NAME = re.compile(r'^cspr-h(\d+)-[0-9a-f]+-(planner|drive|logger|probe)$')
PACKAGE_PARENT = Path(__file__).resolve().parents[1]
PROFILE_NAME = 'fastdds_hosts.xml'
PR_SET_PDEATHSIG = 1
CLONE_NEWNET = 0x40000000
ARP_RETRY_MS = 100


def hosts_profile() -> str:
    """Return the path of config/fastdds_hosts.xml (UDPv4 only, 1 s lease)."""
    from .requests import config_dir
    return os.path.join(config_dir(), PROFILE_NAME)


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run ``ip ARGS``; raise with its stderr when ``check`` and it fails."""
    done = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=30)
    if check and done.returncode != 0:
        raise RuntimeError(f'ip {" ".join(args)}: {done.stderr.strip()}')
    return done


def address(host: str, peer: str) -> str:
    """Return the address of ``host`` on its link to ``peer``."""
    low, high = sorted((NUMBER[host], NUMBER[peer]))
    return f'10.213.{low}{high}.{NUMBER[host]}'


def interface(peer: str) -> str:
    """Return the name of the veth end that leads to ``peer`` (inside any namespace)."""
    return f'to-{peer}'


def static_peers(host: str, peers: Optional[Sequence[str]] = None) -> str:
    """Return ROS_STATIC_PEERS for ``host``: its peers' addresses on the links to them."""
    return ';'.join(address(peer, host) for peer in (peers or HOSTS) if peer != host)


def namespaces_supported() -> Tuple[bool, str]:
    """Return whether this process can make network namespaces, and why not if it cannot."""
    if shutil.which('ip') is None:
        return False, 'the ip command (iproute2) is missing'
    if os.geteuid() != 0:
        return False, 'network namespaces need root (CAP_NET_ADMIN and CAP_SYS_ADMIN)'
    probe = f'{NAME_PREFIX}{os.getpid()}-0-probe'  # swept like the hosts if left behind
    made = _ip('netns', 'add', probe, check=False)
    if made.returncode != 0:
        return False, f'ip netns add failed: {made.stderr.strip()}'
    _ip('netns', 'del', probe, check=False)
    return True, ''


def _pid_alive(pid: int) -> bool:
    return Path(f'/proc/{pid}').exists()


def namespace_names() -> List[str]:
    """Return every network namespace name ``ip netns list`` shows."""
    out = _ip('-j', 'netns', 'list', check=False).stdout.strip()
    return [entry['name'] for entry in json.loads(out)] if out else []


def sweep_leftovers() -> List[str]:
    """Delete the test namespaces of runs whose process is gone; return their names."""
    swept = []
    for name in namespace_names():
        match = NAME.match(name)
        if match and not _pid_alive(int(match.group(1))):
            _kill_inside(name)
            _ip('netns', 'del', name, check=False)
            swept.append(name)
    return swept


def root_veths() -> List[str]:
    """Return the names of the veth interfaces in the root namespace."""
    out = _ip('-j', 'link', 'show', 'type', 'veth', check=False).stdout.strip()
    return [entry['ifname'] for entry in json.loads(out)] if out else []


def _kill_inside(namespace: str) -> None:
    """SIGKILL every process that still runs inside ``namespace``."""
    pids = _ip('netns', 'pids', namespace, check=False).stdout.split()
    for pid in pids:
        try:
            os.kill(int(pid), signal.SIGKILL)
        except (ProcessLookupError, ValueError):
            pass


def die_with_parent() -> None:
    """In the child: SIGKILL when the test process dies, so nothing outlives a killed run."""
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


class Hosts:
    """Three namespaces joined pairwise by veth links; see the module docstring."""

    def __init__(self) -> None:
        self.prefix = f'{NAME_PREFIX}{os.getpid()}-{secrets.token_hex(3)}'
        self.made: List[str] = []
        self.procs: List[subprocess.Popen] = []

    def namespace(self, host: str) -> str:
        """Return the namespace name of ``host``."""
        return f'{self.prefix}-{host}'

    def create(self) -> None:
        """Make the namespaces, their loopbacks and the three veth links, all up."""
        for host in HOSTS:
            name = self.namespace(host)
            _ip('netns', 'add', name)
            self.made.append(name)
            # No IPv6: the test subnet's addresses are the only ones besides 127.0.0.1.
            self.run(host, ['sysctl', '-q', '-w', 'net.ipv6.conf.all.disable_ipv6=1',
                            'net.ipv6.conf.default.disable_ipv6=1'])
            _ip('-n', name, 'link', 'set', 'lo', 'up')
        for a, b in LINKS:
            _ip('link', 'add', interface(b), 'netns', self.namespace(a), 'type', 'veth',
                'peer', 'name', interface(a), 'netns', self.namespace(b))
            for host, peer in ((a, b), (b, a)):
                ns = self.namespace(host)
                _ip('-n', ns, 'addr', 'add', f'{address(host, peer)}/24', 'dev', interface(peer))
                # An unanswered ARP request retried after 0.1 s, not 1 s (module docstring).
                self.run(host, ['sysctl', '-q', '-w', f'net.ipv4.neigh.{interface(peer)}.'
                                f'retrans_time_ms={ARP_RETRY_MS}'])
                _ip('-n', ns, 'link', 'set', interface(peer), 'up')
        self.wait_links(True)

    def link_states(self, hosts: Sequence[str] = HOSTS) -> Dict[str, str]:
        """Return the operstate of the veth ends in ``hosts``, keyed 'a>b' (a's end of a-b)."""
        states = {}
        for host in hosts:
            out = _ip('-n', self.namespace(host), '-j', 'link', 'show', check=False).stdout
            for entry in json.loads(out or '[]'):
                name = entry['ifname'].split('@')[0]
                if name.startswith('to-'):
                    states[f'{host}>{name[3:]}'] = entry.get('operstate', '?')
        return states

    def wait_links(self, up: bool, ends: Optional[Sequence[str]] = None,
                   timeout: float = 10.0) -> None:
        """
        Poll until the veth ``ends`` ('a>b'; default all) are UP, or none is; raise late.

        A participant lists its interfaces once, when it is created: one created before its
        veth has carrier never announces that address, and its peers never reach it.
        """
        deadline = time.monotonic() + timeout
        wanted = ends or [f'{a}>{b}' for a, b in LINKS] + [f'{b}>{a}' for a, b in LINKS]
        # Only the namespaces asked about: each look is an ip command (slow under load).
        where = sorted({end.split('>')[0] for end in wanted})
        while True:
            states = self.link_states(where)
            if all((states.get(end) == 'UP') == up for end in wanted):
                return
            if time.monotonic() > deadline:
                raise RuntimeError(f'veth links not {"up" if up else "down"}: {states}')
            time.sleep(0.01)

    def wait_links_of(self, a: str, b: str, up: bool, timeout: float = 10.0) -> None:
        """Poll until both ends of link a-b are UP, or neither is."""
        self.wait_links(up, [f'{a}>{b}', f'{b}>{a}'], timeout)

    def run(self, host: str, args: Sequence[str]) -> str:
        """Run a short command inside ``host`` and return its stdout; raise if it fails."""
        done = subprocess.run(self.exec_prefix(host) + list(args), capture_output=True,
                              text=True, timeout=30)
        if done.returncode != 0:
            raise RuntimeError(f'{host}: {" ".join(args)}: {done.stderr.strip()}')
        return done.stdout

    def exec_prefix(self, host: str) -> List[str]:
        """Return the command prefix that runs a command inside ``host``."""
        return ['ip', 'netns', 'exec', self.namespace(host)]

    def env(self, host: str, domain: int, base: Optional[Dict[str, str]] = None,
            peers: Optional[Sequence[str]] = None) -> Dict[str, str]:
        """
        Return the ROS environment of a process on ``host`` (the deployment recipe).

        ``peers``: the hosts of the deployment (default all three); the static peers are the
        others' addresses.
        """
        env = dict(os.environ if base is None else base)
        env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   ROS_STATIC_PEERS=static_peers(host, peers),
                   FASTRTPS_DEFAULT_PROFILES_FILE=hosts_profile(), SKIP_DEFAULT_XML_FILE='1',
                   PYTHONUNBUFFERED='1')
        env.pop('ROS_LOCALHOST_ONLY', None)
        env.pop('FASTDDS_BUILTIN_TRANSPORTS', None)  # the profile sets the transports
        env['PYTHONPATH'] = os.pathsep.join(
            [str(PACKAGE_PARENT)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
        return env

    def popen(self, host: str, args: Sequence[str], env: Dict[str, str],
              **kwargs) -> subprocess.Popen:
        """Start ``args`` inside ``host``; it dies with this process and on ``destroy``."""
        proc = subprocess.Popen(self.exec_prefix(host) + list(args), env=env,
                                preexec_fn=die_with_parent, **kwargs)
        self.procs.append(proc)
        return proc

    @contextmanager
    def entered(self, host: str) -> Iterator[None]:
        """
        Run the calling thread inside ``host`` (threads it starts too); back at the end.

        For a process that is itself on a host, as the demo's client is on the planner: call
        it before rclpy creates its participant, whose threads then start inside.
        """
        setns = ctypes.CDLL(None, use_errno=True).setns
        here = os.open('/proc/thread-self/ns/net', os.O_RDONLY)
        there = os.open(f'/run/netns/{self.namespace(host)}', os.O_RDONLY)
        try:
            if setns(there, CLONE_NEWNET) != 0:
                raise OSError(ctypes.get_errno(), f'setns into {self.namespace(host)} failed')
            yield
        finally:
            setns(here, CLONE_NEWNET)
            os.close(here)
            os.close(there)

    def set_link(self, a: str, b: str, up: bool) -> Tuple[int, int]:
        """Take link a-b down or up at a's end (the peer loses carrier): time_ns before, after."""
        at_ns = time.time_ns()
        _ip('-n', self.namespace(a), 'link', 'set', interface(b), 'up' if up else 'down')
        return at_ns, time.time_ns()

    def kill_host(self, host: str) -> int:
        """SIGKILL every process inside ``host`` (the host is gone); return time_ns."""
        at_ns = time.time_ns()
        _kill_inside(self.namespace(host))
        return at_ns

    def counters(self, a: str, b: str) -> Dict[str, int]:
        """Return the packet and byte counters of a's end of link a-b."""
        out = _ip('-n', self.namespace(a), '-s', '-j', 'link', 'show', 'dev', interface(b))
        stats = json.loads(out.stdout)[0]['stats64']
        return {'rx_packets': stats['rx']['packets'], 'rx_bytes': stats['rx']['bytes'],
                'tx_packets': stats['tx']['packets'], 'tx_bytes': stats['tx']['bytes']}

    def _proc_net(self, host: str, name: str, prefix: str) -> Dict[str, int]:
        """Return one table of /proc/net/snmp or netstat inside ``host`` (per namespace)."""
        lines = [line.split() for line in self.run(host, ['cat', f'/proc/net/{name}'])
                 .splitlines() if line.startswith(prefix)]
        return dict(zip(lines[0][1:], (int(x) for x in lines[1][1:])))

    def udp_errors(self, host: str) -> Dict[str, int]:
        """Return ``host``'s UDP receive errors: datagrams dropped for a full socket buffer."""
        fields = self._proc_net(host, 'snmp', 'Udp:')
        return {'rcvbuf_errors': fields.get('RcvbufErrors', 0),
                'in_errors': fields.get('InErrors', 0)}

    def multicast(self, host: str) -> Dict[str, int]:
        """Return ``host``'s IPv4 multicast packets in and out (the veths count none)."""
        fields = self._proc_net(host, 'netstat', 'IpExt:')
        return {'in': fields.get('InMcastPkts', 0), 'out': fields.get('OutMcastPkts', 0)}

    def all_counters(self) -> Dict[str, Dict[str, int]]:
        """Return the counters of both ends of every link, keyed 'a>b' (a's end)."""
        out = {}
        for a, b in LINKS:
            out[f'{a}>{b}'] = self.counters(a, b)
            out[f'{b}>{a}'] = self.counters(b, a)
        return out

    def destroy(self) -> None:
        """Kill every process inside, delete the namespaces (their veths go with them)."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
        for name in self.made:
            _kill_inside(name)
        for proc in self.procs:
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                pass
        for name in self.made:
            _ip('netns', 'del', name, check=False)
        self.made = []

    def remains(self) -> List[str]:
        """Return what is left of these hosts: namespaces, root veths named like ours."""
        ours = [n for n in namespace_names() if n.startswith(self.prefix)]
        names = {interface(h) for h in HOSTS}
        return ours + [f'veth {v}' for v in root_veths() if v.split('@')[0] in names]


@contextmanager
def made_hosts() -> Iterator[Hosts]:
    """Sweep leftovers, make the three hosts, yield them; always destroy them and check."""
    sweep_leftovers()
    hosts = Hosts()
    try:
        hosts.create()
        yield hosts
    finally:
        hosts.destroy()
        left = hosts.remains()
        if left:
            raise RuntimeError(f'test hosts left behind: {left}')


@contextmanager
def as_process_on(hosts: Hosts, host: str, domain: int) -> Iterator[None]:
    """Make this process one of ``host``'s: its namespace and ROS environment, until the end."""
    saved = dict(os.environ)
    os.environ.update(hosts.env(host, domain, saved))
    try:
        with hosts.entered(host):
            yield
    finally:
        os.environ.clear()
        os.environ.update(saved)
