"""
Test hosts and discovery across them (issue 13): namespaces, the recipe, a first real run.

The hosts are network namespaces joined by veth links (cspr_dynamic_traj/hosts.py); every
DDS packet of these tests stays inside them. The discovery recipe of msg_docs/deployment.md
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, ``ROS_STATIC_PEERS`` = the other hosts,
config/fastdds_hosts.xml) is what every process here runs with, and what is verified:
unicast only (no multicast reaches any veth), and nothing found without the static peers.
"""

import json
import math
import os
import re
import subprocess
import sys
import time

from conftest import new_domain_id
from cspr_dynamic_traj import hosts as nethosts
from cspr_dynamic_traj.bag.reader import open_bag
from cspr_dynamic_traj.demo import TOPICS
from linkfaults import kinds
from live_nodes import Proc
from nethosts import call, diag, hosts_or_skip, INITIAL, plan_end_s, REST, \
    start_node, start_probe, start_recorder, stop_all, TRAJECTORY_TOPIC
import numpy as np
import pytest
import yaml

SMALL = {'center': [0.0, 0.0, 1.5], 'amplitude': [0.3, 0.3, 0.1],
         'phase': [0.0, math.pi / 2, 0.6], 'omega': 2.26}

# A reliable talker or listener of std_msgs/String on /hosts_check; prints one JSON line.
PAIR = r"""
import json, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
role, seconds = sys.argv[1], float(sys.argv[2])
rclpy.init()
node = rclpy.create_node('hosts_' + role)
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
got, sent, matched = [], 0, None
start = time.monotonic()
if role == 'talk':
    pub = node.create_publisher(String, '/hosts_check', qos)
sub = node.create_subscription(String, '/hosts_check', lambda m: got.append(m.data), qos) \
    if role == 'listen' else None
while time.monotonic() - start < seconds:
    rclpy.spin_once(node, timeout_sec=0.01)
    if role == 'talk' and pub.get_subscription_count() > 0:
        matched = matched or time.monotonic() - start
        pub.publish(String(data=str(sent)))
        sent += 1
print(json.dumps({'sent': sent, 'received': len(got), 'matched_s': matched}), flush=True)
"""


@pytest.fixture
def hosts():
    """Three fresh test hosts; skipped where namespaces cannot be made."""
    with hosts_or_skip() as made:
        yield made


def test_hosts_have_only_test_addresses_and_leave_nothing(hosts):
    """Each host: its loopback and two veth ends on the test subnet, no route elsewhere."""
    for host in nethosts.HOSTS:
        addresses = json.loads(hosts.run(host, ['ip', '-j', 'addr', 'show']))
        found = {a['ifname']: sorted(i['local'] for i in a['addr_info']) for a in addresses}
        peers = [p for p in nethosts.HOSTS if p != host]
        expected = {'lo': ['127.0.0.1']}
        expected.update({nethosts.interface(p): [nethosts.address(host, p)] for p in peers})
        assert found == expected, (host, found)
        routes = json.loads(hosts.run(host, ['ip', '-j', 'route', 'show']))
        assert sorted(r['dst'] for r in routes) == sorted(
            f'{nethosts.address(host, p).rsplit(".", 1)[0]}.0/24' for p in peers), routes
        assert 'default' not in hosts.run(host, ['ip', 'route', 'show', 'table', 'all'])
        for peer in peers:  # ARP retried after 0.1 s once a cut link is back
            key = f'net.ipv4.neigh.{nethosts.interface(peer)}.retrans_time_ms'
            assert hosts.run(host, ['sysctl', '-n', key]).strip() == str(nethosts.ARP_RETRY_MS)
    assert hosts.link_states() == {f'{a}>{b}': 'UP' for a in nethosts.HOSTS
                                   for b in nethosts.HOSTS if a != b}
    hosts.set_link('planner', 'drive', False)
    hosts.wait_links_of('planner', 'drive', False)
    states = hosts.link_states()
    assert states['planner>drive'] == 'DOWN' and states['drive>logger'] == 'UP', states
    print(f'\ntest hosts {hosts.prefix}: {nethosts.namespace_names()}; link states with '
          f'planner-drive down: {states}')


def test_sweep_removes_a_killed_runs_hosts_only():
    """A namespace named after a dead process is swept; one of a live process is kept."""
    ok, why = nethosts.namespaces_supported()
    if not ok:
        pytest.skip(f'test hosts need network namespaces: {why}')
    dead = subprocess.Popen(['true'])
    dead.wait()
    stale = f'{nethosts.NAME_PREFIX}{dead.pid}-abc123-drive'
    live = f'{nethosts.NAME_PREFIX}{os.getpid()}-abc123-drive'
    for name in (stale, live):
        subprocess.run(['ip', 'netns', 'add', name], check=True)
    try:
        swept = nethosts.sweep_leftovers()
        names = nethosts.namespace_names()
        assert stale in swept and stale not in names
        assert live in names and live not in swept
    finally:
        for name in (stale, live):
            subprocess.run(['ip', 'netns', 'del', name], capture_output=True)
    assert not {stale, live} & set(nethosts.namespace_names())


def _multicast(hosts, before=None) -> dict:
    """Return each host's IPv4 multicast packets in and out (less ``before``)."""
    now = {h: hosts.multicast(h) for h in nethosts.HOSTS}
    if before is None:
        return now
    return {h: {k: v - before[h][k] for k, v in c.items()} for h, c in now.items()}


def _pair(hosts, env_of, seconds: float = 8.0) -> dict:
    """Talker in planner, listener in drive, each with env_of(host); return both reports."""
    procs = {}
    for role, host in (('listen', 'drive'), ('talk', 'planner')):
        procs[role] = hosts.popen(host, [sys.executable, '-c', PAIR, role, str(seconds)],
                                  env_of(host), stdout=subprocess.PIPE, text=True)
    return {role: json.loads(p.communicate(timeout=seconds + 60)[0].splitlines()[-1])
            for role, p in procs.items()}


@pytest.mark.slow
def test_discovery_recipe_unicast_across_hosts_and_nothing_without_peers(hosts):
    """
    The recipe finds the peers by unicast only; without the peers nothing is found.

    LOCALHOST + ROS_STATIC_PEERS + the UDP profile: matched and delivered over the veth,
    never a multicast packet; LOCALHOST without the peers: no match, no packet at all;
    SUBNET without peers: found by multicast, which reaches every link (the logger too).
    """
    domain = new_domain_id()
    before, mc0 = hosts.all_counters(), _multicast(hosts)
    recipe = _pair(hosts, lambda host: hosts.env(host, domain))
    after, multicast = hosts.all_counters(), _multicast(hosts, mc0)
    crossed = {k: after[k]['tx_packets'] - before[k]['tx_packets'] for k in after}
    data = after['drive>planner']['rx_bytes'] - before['drive>planner']['rx_bytes']

    def no_peers(host: str) -> dict:
        env = hosts.env(host, domain)
        env.pop('ROS_STATIC_PEERS')
        return env
    before = hosts.all_counters()
    alone = _pair(hosts, no_peers)
    after = hosts.all_counters()
    alone_crossed = {k: after[k]['tx_packets'] - before[k]['tx_packets'] for k in after}

    def subnet(host: str) -> dict:
        return dict(no_peers(host), ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
    mc0, before = _multicast(hosts), hosts.all_counters()
    multi = _pair(hosts, subnet)
    multi_mc, after = _multicast(hosts, mc0), hosts.all_counters()
    to_logger = {k: after[k]['tx_packets'] - before[k]['tx_packets'] for k in after
                 if k.endswith('>logger')}
    print(f'\ndiscovery: LOCALHOST + static peers: {recipe}; packets sent per veth end '
          f'{crossed}, {data} bytes into the drive; multicast received {multicast}. '
          f'LOCALHOST without peers: {alone}; packets {alone_crossed}. SUBNET without peers: '
          f'{multi}; multicast packets {multi_mc}, packets sent towards the empty logger '
          f'{to_logger}')
    assert recipe['talk']['matched_s'] is not None and recipe['talk']['matched_s'] < 5.0
    assert recipe['listen']['received'] > 0.5 * recipe['talk']['sent'] > 100
    assert crossed['planner>drive'] > recipe['listen']['received']
    assert not any(n for c in multicast.values() for n in c.values()), multicast
    assert alone['talk']['matched_s'] is None and alone['listen']['received'] == 0
    assert not any(alone_crossed.values()), alone_crossed
    # SUBNET finds the others by multicast on every link (what the recipe avoids).
    assert multi['listen']['received'] > 100
    assert multi_mc['planner']['out'] > 0 and multi_mc['drive']['out'] > 0
    assert all(to_logger.values()), to_logger  # no peer there: only multicast goes there


@pytest.mark.slow
@pytest.mark.parametrize('machines', [3, 2])
def test_small_ellipse_across_hosts(hosts, tmp_path, machines):
    """
    Generator and operator in planner, wall-clock simulator in drive, recorder in logger.

    The simulator follows ``cable_trajectory`` (its default), at rest where the generator
    starts. With two machines the recorder runs in planner (a workstation and the robot
    computer; each one's static peer is the other). Start the small ellipse, then stop: the
    simulator follows (no slack, within 1 mm), the bag holds the stream, and the veth
    counters show that it crossed, on the links of the deployment only.
    """
    domain = new_domain_id()
    bag = tmp_path / 'bag'
    peers = None if machines == 3 else ['planner', 'drive']
    where = 'logger' if machines == 3 else 'planner'
    procs = []
    try:
        rec = start_recorder(hosts, where, domain, bag, tmp_path, peers=peers,
                             topics=TOPICS + [TRAJECTORY_TOPIC])
        procs.append(rec)
        probe = start_probe(hosts, 'drive', domain, tmp_path, '--drive', '--diag', peers=peers)
        procs.append(probe)
        procs.append(start_node(hosts, 'drive', 'simulator', domain, tmp_path, *INITIAL,
                                peers=peers))
        gen = start_node(hosts, 'planner', 'generator', domain, tmp_path, *REST, peers=peers)
        procs.append(gen)
        probe.wait_for(lambda: diag(probe, 'winch_simulator', _running), 60,
                       'a running simulator')
        rec.wait_for(lambda: rec.log_text().count('subscribed to') >= 8, 30,
                     'recorder subscriptions')
        counters0, t0 = hosts.all_counters(), time.time_ns()
        code, verdict = call(hosts, 'planner', domain, 'start', peers=peers, **SMALL)
        assert code == 0, verdict
        started_ns = time.time_ns()
        moving_s = plan_end_s(verdict) + 3 * 2 * math.pi / SMALL['omega']
        probe.wait_for(lambda: probe.of('bin')[-1]['t'] > started_ns + moving_s * 1e9,
                       moving_s + 30, 'three periods of motion')
        code, stopped = call(hosts, 'planner', domain, 'stop', peers=peers)
        assert code == 0, stopped
        stop_ns = time.time_ns() + plan_end_s(stopped) * 1e9
        probe.wait_for(lambda: probe.of('bin')[-1]['t'] > stop_ns + 2e9, 60, 'rest')
        counters1 = hosts.all_counters()
        gen_diag = diag(probe, 'trajectory_generator')[-1]
        # The drive's report of the run, before the stop: the generator goes first, and a
        # drive still up 0.25 s later reports the lost stream (seen in a loaded run).
        sim = diag(probe, 'winch_simulator')[-1]['values']
    finally:
        stop_all(*reversed(procs))
    bins = [b for b in probe.of('bin') if b['t'] >= t0]
    track = max(b['track'] for b in bins)
    tension = min(b['tension_min'] for b in bins if b['tension_min'] is not None)
    path = np.array([b['p'] for b in bins if b['p'] is not None])
    span = path.max(axis=0) - path.min(axis=0)
    received = len([e for e in probe.of('tr') if e['arrival'] >= t0])
    with open_bag(bag) as recorded:
        counts = {t: i.count for t, i in recorded.topics.items()}
    sent = {k: counters1[k]['tx_bytes'] - counters0[k]['tx_bytes'] for k in counters1}
    print(f'\nacross {machines} hosts: small ellipse started and stopped; end-effector span '
          f'{span.round(3)} m; max tracking error {1e3 * track:.3f} mm, min tension '
          f'{tension:.2f} N, slack events {sim["slack events"]}, watchdog trips '
          f'{sim["watchdog trips"]}, commands accepted {sim["commands accepted"]}, refused '
          f'{sim["bad commands by kind"]}, latency p50/p99 {sim["latency_p50_ms"]}/'
          f'{sim["latency_p99_ms"]} ms; trajectories received in drive {received}, generator '
          f'published {gen_diag["values"].get("trajectories_published")}; bag in {where}: '
          f'{counts}; bytes sent per veth end during the run: {sent}; load '
          f'{os.getloadavg()}')
    assert sim['slack events'] == '0' and tension > 0.5 and sim['watchdog trips'] == '0'
    assert track < 1e-3  # followed: within 1 mm of the trajectory in force
    assert span[0] > 0.5 and span[1] > 0.5  # the ellipse was run: 2 x 0.3 m amplitudes
    assert counts['/cspr/cable_trajectory'] > 0.9 * received > 200
    assert counts['/cspr/joint_states'] > 5000 and counts['/cspr/winch_simulator/end_effector']
    # Trajectories (each at least the 0.5 s horizon at 500 Hz: 251 points, 26 kB) into the
    # drive and the recorder, joint states (~130 B at 500 Hz) out.
    assert sent['planner>drive'] > 26_000 * received
    assert sent['drive>planner'] > 100 * counts['/cspr/joint_states']
    if machines == 3:
        assert sent['planner>logger'] > 26_000 * received
        assert sent['drive>logger'] > 100 * counts['/cspr/joint_states']
    else:  # the logger is no peer of anybody: not one byte towards it
        assert sent['planner>logger'] == 0 and sent['drive>logger'] == 0, sent


def _running(d: dict) -> bool:
    return d['values'].get('state', '').startswith('running')


def _status(probe: Proc, since_ns: int = 0) -> dict:
    """Return the generator's last ~/status a probe saw (arrived since), or {}."""
    seen = [e for e in probe.of('status') if e['arrival'] >= since_ns]
    return yaml.safe_load(seen[-1]['data']) if seen else {}


@pytest.mark.slow
@pytest.mark.parametrize('offset', [2.0, -2.0, 0.2, -0.2])
def test_the_drive_refuses_trajectories_off_its_clock(hosts, tmp_path, offset):
    """
    The generator's stamps shifted by ``stamp_offset``: off the drive's clock or not.

    Beyond the drive's stamp_tolerance (1 s) every trajectory is refused, its diagnostics
    say why (kind ``stamp``, by how much, ahead or behind), the robot stays at rest, and
    the generator learns from the drive's joint_states that its start was never followed.
    Within the tolerance the trajectories are followed: the small ellipse runs.
    """
    domain = new_domain_id()
    procs = []
    try:
        probe = start_probe(hosts, 'drive', domain, tmp_path, '--drive', '--diag')
        planner = start_probe(hosts, 'planner', domain, tmp_path, '--diag', '--status')
        procs += [probe, planner]
        procs.append(start_node(hosts, 'drive', 'simulator', domain, tmp_path, *INITIAL))
        procs.append(start_node(hosts, 'planner', 'generator', domain, tmp_path, *REST,
                                '-p', f'stamp_offset:={offset}'))
        planner.wait_for(lambda: _status(planner).get('robot_state') == 'known', 60,
                         'the generator knowing the robot')
        t0 = time.time_ns()
        code, verdict = call(hosts, 'planner', domain, 'start', **SMALL)
        assert code == 0, verdict
        # The drive runs the plan |offset| later (or earlier) than the generator's clock.
        moving_s = plan_end_s(verdict) + 2 * 2 * math.pi / SMALL['omega'] + abs(offset)
        probe.wait_for(lambda: probe.of('bin')[-1]['t'] > t0 + moving_s * 1e9, moving_s + 30,
                       'the start and two periods')
        if abs(offset) > 0.25:
            planner.wait_for(lambda: (_status(planner, t0).get('stream', {}).get(
                'last_lapse') or {}).get('detected_by') == 'joint_states' and _status(
                    planner).get('phase') == 'REST', 20,
                'the generator learning that its start was not followed')
        sim = diag(probe, 'winch_simulator')[-1]
        status = _status(planner)
    finally:
        stop_all(*reversed(procs))
    bins = [b for b in probe.of('bin') if b['t'] >= t0 and b['p'] is not None]
    path = np.array([b['p'] for b in bins])
    span = path.max(axis=0) - path.min(axis=0)
    values = sim['values']
    refused = kinds(values['bad commands by kind'])
    lapse = status['stream']['last_lapse'] or {}
    print(f"\nstamp_offset {offset:+g} s: drive {sim['message']!r}; accepted "
          f"{values['commands accepted']}, refused {refused}; last refused: "
          f"{values['last bad command']!r}; latency p50/p99 {values['latency_p50_ms']}/"
          f"{values['latency_p99_ms']} ms; end-effector span {span.round(3)} m; generator: "
          f"phase {status['phase']}, {lapse.get('message', 'no lapse')!r}; load "
          f'{os.getloadavg()}')
    if abs(offset) > 0.25:
        side = 'ahead of' if offset > 0 else 'behind'
        found = re.search(rf'stamp ([0-9.]+) s {side} the drive clock \(more than '
                          r'stamp_tolerance 1 s[,)]', values['last bad command'])
        assert found and abs(float(found.group(1)) - abs(offset)) < 0.2, values
        assert values['commands accepted'] == '0' and refused.get('stamp', 0) > 20
        assert set(refused) == {'stamp'} and sim['level'] == 1
        assert np.all(span < 1e-4)  # never moved
        assert lapse.get('detected_by') == 'joint_states' and status['phase'] == 'REST'
    else:
        # A trajectory 0.2 s off leaves the network 50 ms within the tolerance: on this loaded
        # machine one may come later than that now and then (printed); the stream goes on.
        assert refused.get('stamp', 0) < 0.5 * int(values['commands accepted'])
        assert span[0] > 0.5 and span[1] > 0.5  # the ellipse ran
        assert values['slack events'] == '0' and float(values['max tracking error [m]']) < 1e-3
        assert status['phase'] == 'PERIODIC' and status['stream']['lapses'] == 0
