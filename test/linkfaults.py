"""
Link faults harness (issue 13): the split system on the test hosts, faults, their figures.

``Rig`` starts the system as a user deploys it: ``cspr-traj record`` in logger, the winch
simulator (wall clock) in drive, the trajectory generator in planner, each from
config/lab_robot.yaml with the deployment recipe's environment, plus an observer
(test/hostprobe.py) in every host. ``Rig.cut`` takes a link down at one end (the peer loses
carrier), holds it down for the fault's length, and brings it up; ``Rig.kill_host`` kills
every process of a host. ``Rig.figures`` measures one fault from what the hosts saw:

* slack events: the simulator's own count (its /diagnostics, seen in drive) since the fault;
* tracking error: the largest ``tracking_error`` (drive's observer, 50 ms bins) since then;
* where the robot ended: the last end-effector position, its distance from the ellipse's
  centre and its largest speed over the last second;
* time to detect: from the fault to the first report of each node that noticed it;
* messages lost: grid points of ``cable_setpoints`` the drive never received (less those
  the generator itself skipped: missing in the logger's bag too, which the planner-logger
  link fed), and joint states missing in the logger's bag that the drive did publish.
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
from nethosts import call, diag, HostProcess, plan_end_s, REST, start_node, start_probe, \
    start_recorder, stop_all
import numpy as np

NS = 1_000_000_000
RATE = 500.0  # control_rate of config/lab_robot.yaml (the default)
PERIOD_NS = int(NS / RATE)
# The lab ellipse: its -x side leaves the static workspace (range 1.53-2.99 rad/s).
LAB = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
       'phase': [0.0, math.pi / 2, 0.6]}
OMEGA = 2.0
SETPOINTS = '/cspr/cable_setpoints'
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

    def text(self) -> str:
        """Return one printable line with every figure."""
        detect = ', '.join(f'{k} {"-" if v is None else f"{v:.3f} s"}'
                           for k, v in self.detect_s.items())
        return (f'{self.fault}: slack events {self.slack_events}; max tracking error '
                f'{1e3 * self.tracking_error_m:.2f} mm; ended at '
                f'{np.round(self.end_position, 3).tolist()} m ({self.end_from_center_m:.3f} m '
                f'from the centre), speed {1e3 * self.end_speed_m_s:.1f} mm/s over the last '
                f'second; detected: {detect}; messages lost {self.lost}; UDP datagrams '
                f'dropped for full socket buffers (load, not the link) {self.udp_drops}; '
                f'load average {os.getloadavg()[0]:.1f}')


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


class Rig:
    """The generator, simulator and recorder on the three test hosts, and their observers."""

    def __init__(self, hosts: nethosts.Hosts, tmp_path: Path) -> None:
        self.hosts, self.tmp = hosts, tmp_path
        self.domain = new_domain_id()
        self.bag = tmp_path / 'bag'
        self.procs: List[HostProcess] = []
        self._udp0 = self.udp_drops()
        self.recorder = self._add(start_recorder(hosts, 'logger', self.domain, self.bag,
                                                 tmp_path))
        self.logger = self._add(start_probe(hosts, 'logger', self.domain, tmp_path, '--diag'))
        self.drive = self._add(start_probe(hosts, 'drive', self.domain, tmp_path, '--drive',
                                           '--diag'))
        self.planner = self._add(start_probe(hosts, 'planner', self.domain, tmp_path,
                                             '--diag', '--status'))
        self.simulator = self._add(start_node(hosts, 'drive', 'simulator', self.domain,
                                              tmp_path))
        self.generator = self._add(start_node(hosts, 'planner', 'generator', self.domain,
                                              tmp_path, *REST))
        self.drive.wait_for(lambda: diag(self.drive, 'winch_simulator',
                                         lambda d: d['values'].get('state') == 'running'),
                            60, 'a running simulator')
        self.recorder.wait_for(lambda: self.recorder.log_text().count('subscribed to') >= 8,
                               30, 'the recorder subscribed')
        self.logger.wait_for(lambda: diag(self.logger, 'run_recorder', lambda d: JOINTS in
                                          d['values'].get('topics watched for gaps', '')),
                             30, 'the recorder watching joint_states')
        self.stopped = False

    def _add(self, proc: HostProcess) -> HostProcess:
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
        import yaml
        report = yaml.safe_load(verdict.split('\n', 1)[1])
        last = [s for s in report['segments'] if s.get('duration')][-1]
        middle = last['t_start'] + last['duration'] / 2 - report['requested_at']
        return called + int(middle * NS)

    def wait_until(self, t_ns: int) -> None:
        """Wait until the drive's observer has a bin past ``t_ns`` (the system runs on)."""
        self.drive.wait_for(lambda: (self.drive.of('bin') or [{'t': 0}])[-1]['t'] > t_ns,
                            (t_ns - time.time_ns()) / NS + 30, 'observation up to then')

    def cut(self, a: str, b: str, seconds: float) -> Tuple[int, int]:
        """Take link a-b down for ``seconds`` (the fault's length), then up: (down, up) ns."""
        down = self.hosts.set_link(a, b, False)
        self.hosts.wait_links_of(a, b, False)
        time.sleep(max(0.0, seconds - (time.time_ns() - down) / NS))
        up = self.hosts.set_link(a, b, True)
        self.hosts.wait_links_of(a, b, True)
        return down, up

    def kill_host(self, host: str) -> int:
        """Kill every process inside ``host`` (gone for good); return the time [ns]."""
        return self.hosts.kill_host(host)

    def stop(self) -> None:
        """Stop generator and simulator, then the observers, the recorder last (bag done)."""
        if not self.stopped:
            self.stopped = True
            stop_all(*reversed(self.procs))

    # -------------------------------------------------------------------- figures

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

    def first_report(self, probe: HostProcess, who: str, test, since_ns: int
                     ) -> Optional[float]:
        """Return seconds from ``since_ns`` to the first matching diagnostic's stamp."""
        found = diag(probe, who, test, since_ns)
        return (found[0]['stamp'] - since_ns) / NS if found else None

    def bag_stamps(self, topic: str) -> List[int]:
        """Return the header stamps of ``topic`` in the logger's bag (its complete chunks)."""
        with open_bag(self.bag) as bag:
            return [_stamp(m.data) for m in bag.messages([topic])]

    def setpoints_lost(self, down: int, up: int, hi: int) -> Dict[str, int]:
        """
        Grid points the drive missed: in the break that spans the outage, and elsewhere.

        Either count leaves out the points the generator itself skipped (missing in the
        logger's bag too). Elsewhere, from a second before the cut to ``hi``, a loaded
        machine loses some (a reader late to acknowledge outlasts the writer's 10 samples).
        """
        lo = down - NS
        gaps = [g for g in self.drive.of('sp_gap') if lo <= g['last'] and g['next'] <= hi]
        bag = self.bag_stamps(SETPOINTS)

        def missing(found) -> int:
            drive = sum(max(0, round((g['next'] - g['last']) / PERIOD_NS) - 1) for g in found)
            skipped = sum(missing_between(bag, g['last'], g['next']) for g in found)
            return max(0, drive - skipped)
        spans = [g for g in gaps if g['last'] <= up and g['next'] >= down]
        return {f'{SETPOINTS} in the outage': missing(spans),
                f'{SETPOINTS} elsewhere': missing([g for g in gaps if g not in spans])}

    def figures(self, fault: str, start_ns: int, lost: Dict[str, int],
                detect: Dict[str, Optional[float]], slack_before: int) -> FaultFigures:
        """Return the figures of a fault that began at ``start_ns`` (observed until now)."""
        track = max([b['track'] for b in self.drive.of('bin') if b['t'] >= start_ns],
                    default=math.nan)
        end, distance, speed = self.end_state()
        drops = {h: n - self._udp0[h] for h, n in self.udp_drops().items()}
        return FaultFigures(fault, self.slack_count() - slack_before, track, end, distance,
                            speed, detect, lost, drops)
