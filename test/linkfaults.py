"""
Link faults harness (issue 13): the split system on the test hosts, faults, their figures.

``Rig`` starts the system as a user deploys it: ``cspr-traj record`` in logger, the winch
simulator in drive (wall clock, following ``cable_trajectory``, at rest where the generator
starts), the trajectory generator in planner, each from config/lab_robot.yaml with the
deployment recipe's environment, plus an observer (test/hostprobe.py) in every host.
``Rig.cut`` takes a link down at one end (the peer loses carrier), holds it down for the
fault's length, and brings it up; ``Rig.kill_host`` kills every process of a host.
``Rig.figures`` measures one fault from what the hosts saw:

* slack events: the simulator's own count (its /diagnostics, seen in drive) since the fault;
* tracking error: the largest ``tracking_error`` (drive's observer, 50 ms bins) since then;
* where the robot ended: the last end-effector position, its distance from the ellipse's
  centre and its largest speed over the last second;
* time to detect: from the fault to the first report of each node that noticed it;
* messages lost: ``cable_trajectory`` messages the generator published (all in the logger's
  bag, which the planner-logger link fed) that never reached the drive, in the outage and
  elsewhere; ``joint_states`` that never reached the planner; and on the drive-logger link
  the joint states missing in the logger's bag that the drive did publish.
"""

import math
import os
from pathlib import Path
import struct
import time
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple

from conftest import new_domain_id
from cspr_dynamic_traj import hosts as nethosts
from cspr_dynamic_traj.bag.reader import open_bag
from cspr_dynamic_traj.demo import TOPICS
from live_nodes import Proc
from nethosts import call, diag, INITIAL, plan_end_s, REST, start_node, \
    start_probe, start_recorder, stop_all, TRAJECTORY_TOPIC
import numpy as np
import yaml

NS = 1_000_000_000
RATE = 500.0  # control_rate of config/lab_robot.yaml (the default)
PERIOD_NS = int(NS / RATE)
# The lab ellipse: its -x side leaves the static workspace (range 1.53-2.99 rad/s).
LAB = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
       'phase': [0.0, math.pi / 2, 0.6]}
OMEGA = 2.0
SETPOINTS = '/cspr/cable_setpoints'
TRAJECTORY = '/cspr/cable_trajectory'
JOINTS = '/cspr/joint_states'


class FaultFigures(NamedTuple):
    """What one fault did, as measured (see the module docstring)."""

    fault: str
    slack_events: int
    tracking_error_m: float
    end_position: List[float]
    end_from_center_m: float
    end_speed_m_s: float
    detect_s: Dict[str, Optional[float]]
    lost: Dict[str, int]
    udp_drops: Dict[str, int]  # datagrams each host's kernel dropped, its socket buffer full
    load: Tuple[float, float, float]

    def text(self) -> str:
        """Return one printable line with every figure."""
        detect = ', '.join(f'{k} {"-" if v is None else f"{v:.3f} s"}'
                           for k, v in self.detect_s.items())
        return (f'{self.fault}: slack events {self.slack_events}; max tracking error '
                f'{1e3 * self.tracking_error_m:.3f} mm; ended at '
                f'{np.round(self.end_position, 3).tolist()} m ({self.end_from_center_m:.4f} m '
                f'from the centre), speed {1e3 * self.end_speed_m_s:.2f} mm/s over the last '
                f'second; detected: {detect}; messages lost {self.lost}; UDP datagrams '
                f'dropped for full socket buffers (load, not the link) {self.udp_drops}; '
                f'load average {" ".join(f"{x:.1f}" for x in self.load)}')


def _stamp(data: bytes) -> int:
    sec, nanosec = struct.unpack_from('<iI', data, 4)
    return sec * NS + nanosec


def missing_between(stamps: Sequence[int], lo: int, hi: int) -> int:
    """Return the grid points missing between consecutive stamps within [lo, hi]."""
    s = np.asarray([x for x in stamps if lo <= x <= hi], dtype=np.int64)
    if s.size < 2:
        return 0
    steps = np.round(np.diff(s) / PERIOD_NS).astype(np.int64)
    return int(np.clip(steps - 1, 0, None).sum())


def kinds(text: str) -> Dict[str, int]:
    """Return the simulator's 'bad commands by kind' ('jump: 3, stamp: 1') as a dict."""
    if not text or text == 'none':
        return {}
    return {k: int(n) for k, n in (item.split(': ') for item in text.split(', '))}


class Rig:
    """The generator, simulator and recorder on the three test hosts, and their observers."""

    def __init__(self, hosts: nethosts.Hosts, tmp_path: Path) -> None:
        self.hosts, self.tmp = hosts, tmp_path
        self.domain = new_domain_id()
        self.bag = tmp_path / 'bag'
        self.procs: List[Proc] = []
        self._udp0 = self.udp_drops()
        self.recorder = self._add(start_recorder(hosts, 'logger', self.domain, self.bag,
                                                 tmp_path, topics=TOPICS + [TRAJECTORY_TOPIC]))
        self.logger = self._add(start_probe(hosts, 'logger', self.domain, tmp_path, '--diag'))
        self.drive = self._add(start_probe(hosts, 'drive', self.domain, tmp_path, '--drive',
                                           '--diag'))
        self.planner = self._add(start_probe(hosts, 'planner', self.domain, tmp_path,
                                             '--diag', '--status', '--joints'))
        self.simulator = self._add(start_node(hosts, 'drive', 'simulator', self.domain,
                                              tmp_path, *INITIAL))
        self.generator = self._add(start_node(hosts, 'planner', 'generator', self.domain,
                                              tmp_path, *REST))
        self.planner.wait_for(lambda: self.generator_status().get('robot_state') == 'known',
                              60, 'the generator knowing the robot')
        self.drive.wait_for(lambda: diag(self.drive, 'winch_simulator',
                                         lambda d: d['values'].get('state', '').startswith(
                                             'running')),
                            60, 'the simulator following the trajectories')
        self.recorder.wait_for(lambda: self.recorder.log_text().count('subscribed to') >= 8,
                               30, 'the recorder subscribed')
        self.logger.wait_for(lambda: diag(self.logger, 'run_recorder', lambda d: JOINTS in
                                          d['values'].get('topics watched for gaps', '')),
                             30, 'the recorder watching joint_states')
        self.stopped = False
        self.outages: List[Tuple[int, int]] = []

    def _add(self, proc: Proc) -> Proc:
        self.procs.append(proc)
        return proc

    def request(self, service: str, **values) -> Tuple[int, int]:
        """Call a generator service as the operator (in planner): (called_ns, ends_ns)."""
        called = time.time_ns()
        code, verdict = call(self.hosts, 'planner', self.domain, service, **values)
        assert code == 0, f'{service} refused ({code}): {verdict[:600]}'
        return called, time.time_ns() + int(plan_end_s(verdict) * NS)

    def segment_middle_ns(self, service: str, **values) -> int:
        """Call ``service``; return the wall time of the middle of its last segment."""
        called = time.time_ns()
        code, verdict = call(self.hosts, 'planner', self.domain, service, **values)
        assert code == 0, f'{service} refused ({code}): {verdict[:600]}'
        report = yaml.safe_load(verdict.split('\n', 1)[1])
        last = [s for s in report['segments'] if s.get('duration')][-1]
        middle = last['t_start'] + last['duration'] / 2 - report['requested_at']
        return called + int(middle * NS)

    def wait_until(self, t_ns: int) -> None:
        """Wait until the drive's observer has a bin past ``t_ns`` (the system runs on)."""
        self.drive.wait_for(lambda: (self.drive.of('bin') or [{'t': 0}])[-1]['t'] > t_ns,
                            (t_ns - time.time_ns()) / NS + 30, 'observation up to then')

    def cut(self, a: str, b: str, seconds: float) -> Tuple[int, int]:
        """
        Take link a-b down for ``seconds`` (the fault's length), then up: (down, up) [ns].

        ``down``: when the command that takes it down started; ``up``: when the command that
        brings it up returned (an ``ip`` command takes tens of ms on a loaded machine; the
        outage ``up - down`` is printed). Both ends are then seen UP before it returns.
        """
        down, _ = self.hosts.set_link(a, b, False)
        self.hosts.wait_links_of(a, b, False)
        time.sleep(max(0.0, seconds - (time.time_ns() - down) / NS))
        _, up = self.hosts.set_link(a, b, True)
        self.hosts.wait_links_of(a, b, True)
        self.outages.append((down, up))
        return down, up

    def kill_host(self, host: str) -> int:
        """Kill every process inside ``host`` (gone for good); return the time [ns]."""
        return self.hosts.kill_host(host)

    def stop(self) -> None:
        """Stop generator and simulator, then the observers, the recorder last (bag done)."""
        if not self.stopped:
            self.stopped = True
            stop_all(*reversed(self.procs))

    # -------------------------------------------------------------------- what was seen

    def generator_status(self, since_ns: int = 0) -> dict:
        """Return the generator's last ~/status seen in planner (arrived since), or {}."""
        seen = [e for e in self.planner.of('status') if e['arrival'] >= since_ns]
        return yaml.safe_load(seen[-1]['data']) if seen else {}

    def simulator_values(self, since_ns: int = 0) -> dict:
        """Return the keys of the simulator's last diagnostics stamped since, or {}."""
        seen = diag(self.drive, 'winch_simulator', since_ns=since_ns)
        return seen[-1]['values'] if seen else {}

    def udp_drops(self) -> Dict[str, int]:
        """Return each host's UDP datagrams dropped for a full socket buffer so far."""
        return {h: self.hosts.udp_errors(h)['rcvbuf_errors'] for h in nethosts.HOSTS}

    def slack_count(self, until_ns: Optional[int] = None) -> int:
        """Return the simulator's slack-event count in its last report (before until)."""
        seen = diag(self.drive, 'winch_simulator', lambda d: d['arrival'] <= (until_ns or
                                                                              time.time_ns()))
        return int(seen[-1]['values'].get('slack events', 0)) if seen else 0

    def end_state(self, window_s: float = 1.0) -> Tuple[List[float], float, float]:
        """Return the last position, its distance from the centre, the top speed lately."""
        bins = [b for b in self.drive.of('bin') if b['p'] is not None]
        last = bins[-1]
        recent = [b for b in bins if b['p_stamp'] >= last['p_stamp'] - window_s * NS]
        p = np.array([b['p'] for b in recent])
        t = np.array([b['p_stamp'] for b in recent]) / NS
        steps = np.diff(t)
        speeds = np.linalg.norm(np.diff(p, axis=0), axis=1)[steps > 0] / steps[steps > 0]
        return (last['p'], float(np.linalg.norm(np.array(last['p']) - LAB['center'])),
                float(speeds.max()) if speeds.size else math.nan)

    def tracking(self, since_ns: int, until_ns: Optional[int] = None) -> float:
        """Return the largest tracking error [m] the drive reported in [since, until]."""
        return max([b['track'] for b in self.drive.of('bin') if since_ns <= b['t'] <=
                    (until_ns or time.time_ns())], default=math.nan)

    def first_report(self, probe: Proc, who: str, test, since_ns: int,
                     from_ns: Optional[int] = None) -> Optional[float]:
        """Return seconds from ``from_ns`` (default since) to the first matching report."""
        found = diag(probe, who, test, since_ns)
        return (found[0]['stamp'] - (from_ns or since_ns)) / NS if found else None

    def bag_stamps(self, topic: str) -> List[int]:
        """Return the header stamps of ``topic`` in the logger's bag (its complete chunks)."""
        with open_bag(self.bag) as bag:
            return [_stamp(m.data) for m in bag.messages([topic])]

    def trajectories_lost(self, down: int, up: int, hi: int) -> Dict[str, int]:
        """
        Trajectories the generator published (the logger's bag) that the drive never got.

        In the outage: stamped from the cut to the link's return; elsewhere: from a second
        before the cut to ``hi``. The bag must be complete up to ``hi`` (chunks flushed).
        """
        got = {e['stamp'] for e in self.drive.of('tr')}
        sent = [s for s in self.bag_stamps(TRAJECTORY) if down - NS <= s <= hi]
        inside = [s for s in sent if down <= s <= up]
        return {f'{TRAJECTORY} in the outage': sum(s not in got for s in inside),
                f'{TRAJECTORY} published in the outage': len(inside),
                f'{TRAJECTORY} elsewhere': sum(s not in got for s in sent if s not in inside)}

    def joints_lost_towards(self, probe: Proc, down: int, up: int) -> int:
        """Joint states missing in the breaks ``probe`` saw that span the outage."""
        return sum(max(0, round((g['next'] - g['last']) / PERIOD_NS) - 1)
                   for g in probe.of('js_gap') if g['last'] <= up and g['next'] >= down)

    def figures(self, fault: str, start_ns: int, lost: Dict[str, int],
                detect: Dict[str, Optional[float]], slack_before: int) -> FaultFigures:
        """Return the figures of a fault that began at ``start_ns`` (observed until now)."""
        end, distance, speed = self.end_state()
        drops = {h: n - self._udp0[h] for h, n in self.udp_drops().items()}
        if self.outages:
            fault += f' (down {(self.outages[-1][1] - self.outages[-1][0]) / NS:.3f} s)'
        return FaultFigures(fault, self.slack_count() - slack_before, self.tracking(start_ns),
                            end, distance, speed, detect, lost, drops, os.getloadavg())
