"""
A recorded run decoded from its bag: the plotted topics as streams on one time axis.

``read_run(bag)`` finds the topics of ``msg_docs/interfaces.md`` under any namespace
(``find_topics``), decodes them (a damaged message is counted, skipped and noted) and puts
every stream on the generator's plan timeline when the bag holds a status message (the
``time`` of its status and the segments' ``t_start``), else on the time since the first
stamp. ``cable_trajectory`` becomes the command a follower had in force (``commanded``).
"""

from dataclasses import dataclass, field
import math
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import yaml

from ..bag.errors import BagError
from ..core.errors import InvalidInput
from ..core.robot import Robot
from ..core.segments import Segment
from ..wire import CABLE_NAMES, stamp_ns

DEFAULT_NAMESPACE = '/cspr'
JOINT_STATE = 'sensor_msgs/msg/JointState'
POINT_STAMPED = 'geometry_msgs/msg/PointStamped'
STRING = 'std_msgs/msg/String'
JOINT_TRAJECTORY = 'trajectory_msgs/msg/JointTrajectory'
# role: (name under the namespace, message type)
TOPICS = {
    'setpoints': ('cable_setpoints', JOINT_STATE),
    'reference': ('reference/position', POINT_STAMPED),
    'measured': ('joint_states', JOINT_STATE),
    'actual': ('winch_simulator/end_effector', POINT_STAMPED),
    'status': ('trajectory_generator/status', STRING),
    'trajectory': ('cable_trajectory', JOINT_TRAJECTORY),
}


@dataclass
class Stream:
    """One stamped topic: times [s] on the run's axis and per-message values."""

    topic: str
    t: np.ndarray
    values: Dict[str, np.ndarray]


@dataclass
class Run:
    """What a bag says about one run, on one time axis."""

    path: str
    time_label: str
    streams: Dict[str, Stream] = field(default_factory=dict)
    robot: Optional[Robot] = None
    segments: List[dict] = field(default_factory=list)
    notes: List[str] = field(default_factory=list)

    def stream(self, role: str, key: str) -> Optional[Stream]:
        """Return the stream of a role if it has finite values under key, else None."""
        found = self.streams.get(role)
        if found is None or key not in found.values:
            return None
        if not np.any(np.isfinite(found.values[key])):
            return None
        return found

    def topic(self, role: str) -> str:
        """Return the topic name of a role (recorded or expected)."""
        found = self.streams.get(role)
        return found.topic if found else f'{DEFAULT_NAMESPACE}/{TOPICS[role][0]}'

    @property
    def tension_min(self) -> Optional[float]:
        """Return the robot's preload [N], when the status says it."""
        return None if self.robot is None else self.robot.limits.tension_min


def _same_type(a: str, b: str) -> bool:
    return a.replace('/msg/', '/') == b.replace('/msg/', '/')


def find_topics(topics: Dict[str, Any]) -> Dict[str, str]:
    """Map each role to a recorded topic: /cspr/<name> first, else one ending in /<name>."""
    out = {}
    for role, (name, type_name) in TOPICS.items():
        typed = sorted(t for t, info in topics.items() if _same_type(info.type, type_name))
        exact = f'{DEFAULT_NAMESPACE}/{name}'
        if exact in typed:
            out[role] = exact
            continue
        candidates = [t for t in typed if t == '/' + name or t.endswith('/' + name)]
        if candidates:
            out[role] = candidates[0]
    return out


def _joint_values(msg: Any) -> Dict[str, list]:
    names = list(msg.name)
    if all(n in names for n in CABLE_NAMES):
        order = [names.index(n) for n in CABLE_NAMES]
    else:
        order = [0, 1, 2]
    out = {}
    for key in ('position', 'effort'):
        values = list(getattr(msg, key))
        out[key] = [values[k] if k < len(values) else math.nan for k in order]
    return out


def _point_values(msg: Any) -> Dict[str, list]:
    return {'position': [msg.point.x, msg.point.y, msg.point.z]}


def read_run(bag_path: str | os.PathLike) -> Run:
    """Read the run's topics from a bag (raises BagError for a bag that cannot be read)."""
    from rclpy.serialization import deserialize_message

    from ..bag.reader import get_message_class, open_bag

    bag = open_bag(bag_path)
    notes = []
    if bag.truncated:
        notes.append(f'warning: {bag.path}: {bag.problem}; plotting what could be read')
    if bag.message_count == 0:
        raise BagError(f'{bag.path}: no readable messages')
    roles = find_topics(bag.topics)
    if not roles:
        raise BagError(f'{bag.path}: none of the plotted topics is in the bag (topics: '
                       f'{", ".join(sorted(bag.topics)) or "none"}; expected '
                       f'{", ".join(DEFAULT_NAMESPACE + "/" + n for n, _ in TOPICS.values())})')
    by_topic = {topic: role for role, topic in roles.items()}
    classes = {role: get_message_class(TOPICS[role][1]) for role in roles}
    raw: Dict[str, dict] = {role: {'stamp': [], 'log': [], 'values': []} for role in roles}
    statuses: List[Tuple[int, dict]] = []
    commands: List[tuple] = []  # cable_trajectory: (times [ns], lengths, tensions) each
    bad: Dict[str, int] = {}
    with bag:
        for record in bag.messages(sorted(by_topic)):
            role = by_topic[record.topic]
            try:
                if role == 'trajectory':
                    commands.append(_trajectory_points(record.data))
                    raw[role]['stamp'].append(int(commands[-1][0][0]))
                    raw[role]['log'].append(record.log_time_ns)
                    continue
                msg = deserialize_message(record.data, classes[role])
                if role == 'status':
                    status = yaml.safe_load(msg.data)
                    if isinstance(status, dict) and isinstance(status.get('active'), dict):
                        statuses.append((record.log_time_ns, status))
                        continue
                    raise ValueError('not a status mapping')
                values = _point_values(msg) if TOPICS[role][1] == POINT_STAMPED \
                    else _joint_values(msg)
                stamp = stamp_ns(msg.header.stamp)
            except Exception:  # a damaged message is counted and skipped, whatever broke
                bad[record.topic] = bad.get(record.topic, 0) + 1
                continue
            entry = raw[role]
            entry['stamp'].append(stamp)
            entry['log'].append(record.log_time_ns)
            entry['values'].append(values)
    for topic, count in sorted(bad.items()):
        notes.append(f'warning: {count} message(s) of {topic} could not be decoded; skipped')
    return _assemble(str(bag_path), roles, raw, statuses, notes, commands)


def _trajectory_points(data: bytes) -> tuple:
    """Return a cable_trajectory's absolute times [ns], lengths and tensions, cable order."""
    from ..ros import trajectory_cdr
    traj = trajectory_cdr.decode(data)
    names = list(traj.joint_names)
    if traj.positions is None or not traj.time_from_start_ns.size:
        raise ValueError('no points with positions')
    order = [names.index(n) for n in CABLE_NAMES] if all(n in names for n in CABLE_NAMES) \
        else [0, 1, 2]
    t_ns = traj.stamp_ns + traj.time_from_start_ns.astype(np.int64)
    effort = traj.effort[:, order] if traj.effort is not None else \
        np.full((t_ns.size, 3), math.nan)
    return t_ns, traj.positions[:, order], effort


def commanded(commands: Sequence[tuple]) -> tuple:
    """
    Return the command a JTC-style follower had in force: (times [ns], lengths, tensions).

    Each trajectory replaces the one before from its first point on, so of each message
    only the points before the next message's first point are kept (the last one whole).
    """
    ordered = sorted(commands, key=lambda c: int(c[0][0]))
    parts = []
    for k, (t_ns, rho, tau) in enumerate(ordered):
        keep = t_ns < ordered[k + 1][0][0] if k + 1 < len(ordered) else np.ones(t_ns.size, bool)
        parts.append((t_ns[keep], rho[keep], tau[keep]))
    return tuple(np.concatenate(x) for x in zip(*parts))


def _assemble(path: str, roles: Dict[str, str], raw: Dict[str, dict],
              statuses: List[Tuple[int, dict]], notes: List[str],
              commands: Sequence[tuple] = ()) -> Run:
    stamped = {role: entry for role, entry in raw.items() if entry['stamp']}
    origin_ns, label = _time_origin(stamped, statuses)
    run = Run(path, label, notes=notes)
    if commands:
        t_ns, rho, tau = commanded(commands)
        run.streams['trajectory'] = Stream(roles['trajectory'], (t_ns - origin_ns) * 1e-9,
                                           {'position': rho, 'effort': tau})
    for role, entry in stamped.items():
        if role == 'trajectory':
            continue
        stamps = np.array(entry['stamp'], dtype=np.int64)
        order = np.argsort(stamps, kind='stable')
        t = (stamps[order] - origin_ns) * 1e-9
        keys = entry['values'][0].keys()
        values = {k: np.array([v[k] for v in entry['values']], dtype=float)[order] for k in keys}
        run.streams[role] = Stream(roles[role], t, values)
    if statuses:
        # Receive order is publication order: only the first status received can be late
        # (a latched one, delivered when the recorder subscribed), and it is the oldest.
        run.segments = merge_segments([s for _, s in statuses])
        run.robot = _status_robot(statuses, notes)
    return run


def _time_origin(stamped: Dict[str, dict], statuses: List[Tuple[int, dict]]) -> Tuple[int, str]:
    """
    Return the stamp [ns] of plan time 0 and the time axis label.

    A status is published as soon as it changes, so its receive time minus its plan time is
    the generator's start plus a latency (or plus a late subscription for a latched one): the
    smallest such value, moved to the stamps' clock by the setpoints' median receive delay,
    is the plan's origin, whatever clock (wall, sim or replay) stamped the messages. That is
    good to the difference of two latencies; the setpoints are stamped on the generator's
    grid (index / control_rate from the origin), so the estimate is then snapped onto it.
    """
    first = min((min(e['stamp']) for e in stamped.values()), default=0)
    if not statuses or not stamped:
        return first, 'time since the first stamp [s]'
    times = [(log, s.get('time')) for log, s in statuses
             if isinstance(s.get('time'), (int, float))]
    if not times:
        return first, 'time since the first stamp [s]'
    base = min(log - int(round(t * 1e9)) for log, t in times)
    entry = stamped.get('setpoints') or next(iter(stamped.values()))
    delay = int(np.median(np.array(entry['log'], dtype=np.int64)
                          - np.array(entry['stamp'], dtype=np.int64)))
    origin = base - delay
    if 'setpoints' in stamped:
        origin += _grid_offset(np.array(stamped['setpoints']['stamp'], dtype=np.int64), origin)
    return origin, 'plan time [s] (0 = trajectory generator start)'


def _grid_offset(stamps: np.ndarray, origin: int) -> int:
    """Shift [ns] putting regular stamps on the grid origin + k * period (0 if irregular)."""
    steps = np.diff(np.unique(stamps))
    if steps.size < 10:
        return 0
    period = float(np.median(steps))
    turns = 2.0 * math.pi * (stamps - origin) / period
    mean = complex(np.mean(np.cos(turns)), np.mean(np.sin(turns)))
    if abs(mean) < 0.999:  # not one grid (jittered stamps, or several rates)
        return 0
    # stamps = origin + (k + fraction) * period: the true origin is origin + fraction * period
    # or a period earlier. The estimate is late (a status goes out after its setpoint), so
    # only a small fraction is taken as an early estimate.
    fraction = (math.atan2(mean.imag, mean.real) / (2.0 * math.pi)) % 1.0
    return int(round((fraction if fraction < 0.2 else fraction - 1.0) * period))


def merge_segments(statuses: Sequence[dict]) -> List[dict]:
    """Return the run's segments: each status replaces the timeline from its active one on."""
    timeline: List[dict] = []
    for status in statuses:
        active = status.get('active')
        if not isinstance(active, dict) or not isinstance(active.get('t_start'), (int, float)):
            continue
        pending = [p for p in status.get('pending') or [] if isinstance(p, dict)]
        start = active['t_start']
        timeline = [s for s in timeline if s['t_start'] < start - 1e-9] + [active] + pending
    # A segment kept from an older status ends where the next one starts (an open-ended
    # rest or hold is closed by the request that followed it).
    for k in range(len(timeline) - 1):
        seg, gap = timeline[k], timeline[k + 1]['t_start'] - timeline[k]['t_start']
        if seg.get('duration') is None or seg['duration'] > gap + 1e-9:
            timeline[k] = {**seg, 'duration': gap}
    return timeline


def _status_robot(statuses: List[Tuple[int, dict]], notes: List[str]) -> Optional[Robot]:
    from ..requests import ROBOT_KEYS, robot_from_mapping

    data = statuses[-1][1].get('robot')
    if not isinstance(data, dict):
        notes.append('note: the status carries no robot: anchors, workspace, tension_min '
                     'and frequency-change planes are not drawn')
        return None
    try:
        return robot_from_mapping({k: v for k, v in data.items() if k in ROBOT_KEYS})
    except InvalidInput as err:
        notes.append(f'note: the status robot is unusable ({err}): anchors, workspace, '
                     'tension_min and frequency-change planes are not drawn')
        return None


def segment_from_dict(data: dict) -> Segment:
    """Rebuild a Segment from its status dict: ``Segment.from_dict``, laws included."""
    return Segment.from_dict(data)


def planned_stream(run: Run, key: str) -> Tuple[Optional[Stream], str]:
    """Return the plan as sent (cable_setpoints, else cable_trajectory's command), a label."""
    found = run.stream('setpoints', key)
    if found is not None:
        return found, 'planned (cable_setpoints)'
    return run.stream('trajectory', key), 'commanded (cable_trajectory)'
