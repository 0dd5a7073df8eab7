"""
``cspr-traj plot``: figures of a recorded run, and of a check's admissible frequencies.

``plot_bag(bag, out_dir)`` reads a rosbag2 MCAP bag of a run (the topics of
``msg_docs/interfaces.md``, found under any namespace) and writes PNG figures:

* ``tensions.png``: planned and simulated tensions per cable against time, with the phase
  boundaries and the preload ``tension_min`` (the paper's Figs. 3 and 5); planned is
  ``cable_setpoints``, or, in a bag without it, the command a follower of
  ``cable_trajectory`` had in force (each message from its first point on, as a
  joint_trajectory_controller replaces it, its points only: the tails' coarse points are
  joined by straight lines);
* ``path3d.png``: planned and simulated paths, the anchors, the cables at one instant, the
  static workspace (the prism under the anchors' triangle) and the ellipses (Fig. 6);
* ``lengths.png``: planned and measured cable lengths, and measured minus planned;
* ``frequency_change_<n>.png``: for the n-th frequency change, the (psi_ddot, psi_dot^2) plane
  with the paper's ellipses Omega_i, the rectangle R_psi and the curve Gamma_psi (Fig. 4).

A figure whose topics are missing is skipped with a note saying why. The time axis is the
generator's plan timeline (the ``time`` of its status and the segments' ``t_start``) when the
bag holds a status message, else the time since the first stamp. ``check_plot`` draws the
admissible frequency ranges of a ``cspr-traj check`` report. matplotlib is imported only when
a figure is drawn, and only through its Agg canvas: no display and no pyplot state.
"""

import argparse
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import sys
import tempfile
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
import yaml

from .bag.errors import BagError
from .core import coefficients as co
from .core.errors import InvalidInput
from .core.laws import get_frequency_law
from .core.robot import Robot
from .core.segments import Segment

EXIT_OK, EXIT_BAD_INPUT = 0, 2
CABLE_NAMES = ('cable_1', 'cable_2', 'cable_3')
CABLE_COLORS = ('tab:blue', 'tab:orange', 'tab:green')
PLANNED_COLOR, OUTSIDE_COLOR, SIMULATED_COLOR = 'tab:purple', 'crimson', 'saddlebrown'
DPI = 110
CLIP_RATIO = 2.0  # simulated tensions above this times the planned peak are cut off
ELLIPSE_STYLES = (('k', (0, (3, 3))), ('0.35', (0, (6, 2, 1, 2))), ('k', (0, (1, 2))))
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
FIGURES = ('tensions.png', 'path3d.png', 'lengths.png', 'frequency_change_<n>.png')


class PlotError(ValueError):
    """A figure cannot be written; the message is one line naming the path."""


# ---------------------------------------------------------------------------- the run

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


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def read_run(bag_path: str | os.PathLike) -> Run:
    """Read the run's topics from a bag (raises BagError for a bag that cannot be read)."""
    from rclpy.serialization import deserialize_message

    from .bag.reader import get_message_class, open_bag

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
                stamp = _stamp_ns(msg)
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
    from .ros import trajectory_cdr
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
    from .requests import ROBOT_KEYS, robot_from_mapping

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


# ---------------------------------------------------------------------------- output

def prepare_out_dir(out_dir: str | os.PathLike) -> Path:
    """Create the output directory if needed and prove it writable (raises PlotError)."""
    path = Path(out_dir)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise PlotError(f'{path}: output path exists and is not a directory') from None
    except OSError as err:
        raise PlotError(f'{path}: cannot create output directory: {err.strerror}') from None
    try:
        with tempfile.NamedTemporaryFile(dir=path, prefix='.cspr-plot-', suffix='.tmp'):
            pass
    except OSError as err:
        raise PlotError(f'{path}: output directory is not writable: {err.strerror}') from None
    return path


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout='constrained')
    FigureCanvasAgg(fig)
    return fig


def _with_legend_row(fig: Any, ratios: Sequence[float], legend: float) -> Tuple[list, Any]:
    """Stack axes sharing x over a bare axis for the legend (no matplotlib 3.7 'outside')."""
    grid = fig.add_gridspec(len(ratios) + 1, 1, height_ratios=list(ratios) + [legend])
    axes: list = []
    for k in range(len(ratios)):
        axes.append(fig.add_subplot(grid[k], sharex=axes[0] if axes else None))
        if k < len(ratios) - 1:
            axes[-1].tick_params(labelbottom=False)
    holder = fig.add_subplot(grid[-1])
    holder.axis('off')
    return axes, holder


def _save(fig: Any, path: Path) -> str:
    try:
        fig.savefig(path, dpi=DPI)
    except OSError as err:
        raise PlotError(f'{path}: cannot write figure: {err.strerror}') from None
    return str(path)


def plot_bag(bag_path: str | os.PathLike, out_dir: str | os.PathLike,
             notes: Optional[List[str]] = None) -> List[str]:
    """
    Write the figures of a recorded run into out_dir and return their paths.

    Raises PlotError for an output directory that cannot be written (checked before the bag
    is read) and BagError for a bag that cannot be read. Figures that cannot be made are
    skipped with a note: appended to ``notes`` when given, else printed to stderr.
    """
    out = prepare_out_dir(out_dir)
    run = read_run(bag_path)
    said = run.notes
    written: List[str] = []
    makers: List[Tuple[str, Callable[[Run], Optional[Tuple[Any, str]]]]] = [
        ('tensions.png', tensions_figure), ('path3d.png', path3d_figure),
        ('lengths.png', lengths_figure)]
    for name, maker in makers:
        made = maker(run)
        if isinstance(made, str):
            said.append(f'skipped {name}: {made}')
            continue
        written.append(_save(made, out / name))
    changes = [s for s in run.segments if s.get('kind') == 'change_frequency'
               and s.get('duration')]
    if not changes:
        said.append('skipped frequency_change_<n>.png: ' + (
            'no frequency change in the run' if run.segments else
            f'no status message on {run.topic("status")}'))
    elif run.robot is None:
        said.append('skipped frequency_change_<n>.png: the status carries no usable robot')
    for number, data in enumerate(changes, 1):
        if run.robot is None:
            break
        try:
            fig = frequency_change_figure(run, data, number)
        except (KeyError, TypeError, ValueError) as err:
            said.append(f'skipped frequency_change_{number}.png: malformed segment ({err})')
            continue
        written.append(_save(fig, out / f'frequency_change_{number}.png'))
    if notes is None:
        for line in said:
            print(f'cspr-traj plot: {line}', file=sys.stderr)
    else:
        notes.extend(said)
    return written


# ---------------------------------------------------------------------------- time figures

def _phase_marks(ax: Any, run: Run, t_lo: float, t_hi: float, labels: bool = True) -> None:
    """Shade every other phase, draw its boundary and name it at the top."""
    import matplotlib.transforms as mtransforms

    trans = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    shade = False
    for k, seg in enumerate(run.segments):
        start = seg.get('t_start')
        duration = seg.get('duration')
        end = math.inf if duration is None else start + duration
        if duration == 0.0 or end < t_lo or start > t_hi:
            continue
        lo, hi = max(start, t_lo), min(end, t_hi)
        if shade:
            ax.axvspan(lo, hi, color='0.93', zorder=0, lw=0)
        shade = not shade
        if k and start >= t_lo:
            ax.axvline(start, color='0.45', lw=0.8, ls=':', zorder=1)
        if not labels:
            continue
        label = seg.get('phase', str(seg.get('kind', '')).upper())
        w0, w1 = (seg.get('omega') or [0.0, 0.0])[:2]
        if label == 'PERIODIC':
            label += f' \u03c9={w0:.3g}'
        elif label == 'FREQUENCY_CHANGE':
            label = f'\u03c9 {w0:.3g}\u2192{w1:.3g}'
        # A short phase is named left of its start, so that the next name has room.
        narrow = hi - lo < 0.02 * (t_hi - t_lo) and k
        ax.text(lo, 0.985, label + ' ' if narrow else ' ' + label, transform=trans,
                rotation=90, va='top', ha='right' if narrow else 'left', fontsize=7.5,
                color='0.25', clip_on=True, zorder=5,
                bbox={'boxstyle': 'square,pad=0.1', 'facecolor': 'white', 'alpha': 0.75, 'lw': 0})


def _headroom(ax: Any, fraction: float = 0.28) -> None:
    """Leave room above the data for the phase names."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + fraction * (hi - lo))


def _time_range(streams: Sequence[Optional[Stream]]) -> Tuple[float, float]:
    found = [s.t for s in streams if s is not None and s.t.size]
    return min(float(t[0]) for t in found), max(float(t[-1]) for t in found)


def planned_stream(run: Run, key: str) -> Tuple[Optional[Stream], str]:
    """Return the plan as sent (cable_setpoints, else cable_trajectory's command), a label."""
    found = run.stream('setpoints', key)
    if found is not None:
        return found, 'planned (cable_setpoints)'
    return run.stream('trajectory', key), 'commanded (cable_trajectory)'


def tensions_figure(run: Run) -> Any:
    """Draw planned and simulated tensions (Figs. 3 and 5), or return why not."""
    planned, planned_label = planned_stream(run, 'effort')
    simulated = run.stream('measured', 'effort')
    if planned is None and simulated is None:
        return (f'no tensions: none of {run.topic("setpoints")}, {run.topic("trajectory")} '
                f'and {run.topic("measured")} carries effort values')
    from matplotlib.lines import Line2D

    fig = _figure(11.0, 5.8)
    (ax,), holder = _with_legend_row(fig, [1.0], 0.1)
    t_lo, t_hi = _time_range([planned, simulated])
    _phase_marks(ax, run, t_lo, t_hi)
    for i in range(3):
        if planned is not None:
            ax.plot(planned.t, planned.values['effort'][:, i], color=CABLE_COLORS[i], lw=1.5,
                    zorder=3)
        if simulated is not None:
            ax.plot(simulated.t, simulated.values['effort'][:, i], color=CABLE_COLORS[i],
                    lw=0.8, ls='--', alpha=0.7, zorder=2)
    handles = [Line2D([], [], color=c, lw=2, label=f'cable {i + 1}')
               for i, c in enumerate(CABLE_COLORS)]
    if planned is not None:
        handles.append(Line2D([], [], color='k', lw=1.4, label=planned_label))
    if simulated is not None:
        handles.append(Line2D([], [], color='k', lw=0.9, ls='--',
                              label='simulated (joint_states)'))
    ax.axhline(0.0, color='k', lw=0.6)
    tmin = run.tension_min
    if tmin is not None:
        ax.axhline(tmin, color='crimson', lw=1.2, ls='-.')
        handles.append(Line2D([], [], color='crimson', lw=1.2, ls='-.',
                              label=f'tension_min = {tmin:g} N'))
    robot_max = math.inf if run.robot is None else run.robot.limits.tension_max
    source = planned or simulated
    # tension_max is drawn only when the planned (else simulated) tensions come near it.
    show_max = math.isfinite(robot_max) and \
        float(np.nanmax(source.values['effort'])) > 0.5 * robot_max
    if show_max:
        ax.axhline(robot_max, color='crimson', lw=1.2, ls=':')
        handles.append(Line2D([], [], color='crimson', lw=1.2, ls=':',
                              label=f'tension_max = {robot_max:g} N'))
    if planned is not None:
        effort = planned.values['effort']
        k, i = np.unravel_index(np.nanargmin(effort), effort.shape)
        ax.plot(planned.t[k], effort[k, i], 'v', color=CABLE_COLORS[i], ms=8, mec='k')
        handles.append(Line2D([], [], ls='', marker='v', color='0.6', mec='k',
                              label=f'planned minimum {effort[k, i]:.3g} N '
                                    f'(cable {i + 1}, t = {planned.t[k]:.2f} s)'))
    ax.set_xlim(t_lo, t_hi)
    shown = [s.values['effort'] for s in (planned, simulated) if s is not None]
    low = min(0.0, min(float(np.nanmin(e)) for e in shown))
    high = max(float(np.nanmax(e)) for e in shown)
    if planned is not None and simulated is not None:
        # Simulated spikes far above the plan would flatten it: cut them, and say so.
        cap = CLIP_RATIO * float(np.nanmax(planned.values['effort']))
        if high > cap:
            handles.append(Line2D([], [], ls='', marker='^', color='0.4',
                                  label=f'simulated peaks up to {high:.4g} N are cut off'))
            high = cap
    high = max([high] + ([tmin] if tmin is not None else [])
               + ([robot_max] if show_max else []))
    pad = 0.04 * (high - low or 1.0)
    ax.set_ylim(low - pad, high + pad)
    _headroom(ax)
    ax.set_xlabel(run.time_label)
    ax.set_ylabel('cable tension [N]')
    ax.set_title('Cable tensions: planned and simulated, with the phases of the run')
    holder.legend(handles=handles, loc='center', fontsize=8, ncol=4)
    ax.grid(alpha=0.3)
    return fig


def lengths_figure(run: Run) -> Any:
    """Draw planned and measured cable lengths and their difference, or return why not."""
    planned, planned_label = planned_stream(run, 'position')
    measured = run.stream('measured', 'position')
    if planned is None and measured is None:
        return (f'no cable lengths: none of {run.topic("setpoints")}, '
                f'{run.topic("trajectory")} and {run.topic("measured")} carries position '
                'values')
    from matplotlib.lines import Line2D

    both = planned is not None and measured is not None
    fig = _figure(11.0, 7.3 if both else 5.3)
    axes, holder = _with_legend_row(fig, [2.2, 1.0] if both else [1.0],
                                    0.12 if both else 0.08)
    ax = axes[0]
    t_lo, t_hi = _time_range([planned, measured])
    handles = []
    for i in range(3):
        color = CABLE_COLORS[i]
        if planned is not None:
            ax.plot(planned.t, planned.values['position'][:, i], color=color, lw=1.4)
        if measured is not None:
            ax.plot(measured.t, measured.values['position'][:, i], color=color, lw=0.9,
                    ls='--')
        handles.append(Line2D([], [], color=color, lw=2, label=f'cable {i + 1}'))
    if planned is not None:
        handles.append(Line2D([], [], color='k', lw=1.4, label=planned_label))
    if measured is not None:
        handles.append(Line2D([], [], color='k', lw=0.9, ls='--',
                              label='measured (joint_states)'))
    for k, axis in enumerate(axes):
        _phase_marks(axis, run, t_lo, t_hi, labels=k == 0)
        axis.grid(alpha=0.3)
    _headroom(ax)
    ax.set_ylabel('cable length [m]')
    ax.set_title('Cable lengths: planned and measured')
    holder.legend(handles=handles, loc='center', fontsize=8, ncol=5)
    if both:
        err = axes[1]
        for i in range(3):
            ref = np.interp(measured.t, planned.t, planned.values['position'][:, i],
                            left=math.nan, right=math.nan)
            err.plot(measured.t, 1e3 * (measured.values['position'][:, i] - ref),
                     color=CABLE_COLORS[i], lw=0.8)
        err.axhline(0.0, color='k', lw=0.6)
        err.set_ylabel('measured \u2212 planned [mm]')
    else:
        missing = 'measured' if measured is None else 'planned'
        ax.set_title(f'Cable lengths ({missing} lengths not in the bag)')
    axes[-1].set_xlabel(run.time_label)
    axes[-1].set_xlim(t_lo, t_hi)
    return fig


# ---------------------------------------------------------------------------- 3D path

def _outside_distance(robot: Robot, p: np.ndarray) -> np.ndarray:
    """Return the horizontal distance [m] of points outside the anchors' triangle (< 0 in)."""
    lam = robot.static_lambda_z(p)
    edges = np.array([math.hypot(b[0], b[1]) for b in robot.b])
    return np.max(-lam / edges, axis=-1)


def _ellipses(run: Run) -> List[Tuple[np.ndarray, List[float]]]:
    """Return the distinct ellipses the run holds: (points (n, 3), frequencies)."""
    found: List[Tuple[np.ndarray, np.ndarray, List[float]]] = []
    psi = np.linspace(0.0, 2.0 * math.pi, 241)
    for seg in run.segments:
        try:
            scale = float(seg['scale'][1])
            if seg.get('kind') not in ('hold', 'start', 'rescale') or scale == 0.0:
                continue
            center = np.array(seg['center'][1], dtype=float)
            shape = scale * np.array([seg['p_dc'], seg['p_ds']], dtype=float)
            omega = float(seg['omega'][1])
        except (KeyError, TypeError, ValueError, IndexError):
            continue
        for c, s, omegas in found:
            if np.allclose(c, center, atol=1e-6) and np.allclose(s, shape, atol=1e-6):
                if not any(abs(o - omega) < 1e-9 for o in omegas):
                    omegas.append(omega)
                break
        else:
            found.append((center, shape, [omega]))
    return [(c + np.outer(np.sin(psi), s[0]) + np.outer(np.cos(psi), s[1]), omegas)
            for c, s, omegas in found]


def _prism(ax: Any, robot: Robot, z_bottom: float) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    a = robot.anchors
    low = a.copy()
    low[:, 2] = z_bottom
    faces = [a, low] + [np.array([a[j], a[k], low[k], low[j]]) for j, k in
                        ((0, 1), (1, 2), (2, 0))]
    ax.add_collection3d(Poly3DCollection(faces, facecolor='tab:cyan', edgecolor='teal',
                                         alpha=0.10, lw=0.6))


def path3d_figure(run: Run) -> Any:
    """Draw the 3D path with anchors, cables, static workspace and ellipses (Fig. 6)."""
    planned = run.stream('reference', 'position')
    actual = run.stream('actual', 'position')
    if planned is None and actual is None:
        return (f'no path: neither {run.topic("reference")} nor {run.topic("actual")} is in '
                'the bag')
    import mpl_toolkits.mplot3d  # noqa: F401 - registers the 3d projection
    from matplotlib.patches import Patch

    fig = _figure(9.5, 8.5)
    ax = fig.add_subplot(projection='3d')
    points = [s.values['position'] for s in (planned, actual) if s is not None]
    cloud = np.vstack(points + ([run.robot.anchors] if run.robot is not None else []))
    cloud = cloud[np.all(np.isfinite(cloud), axis=1)]
    path_pts = np.vstack(points)
    path_pts = path_pts[np.all(np.isfinite(path_pts), axis=1)]
    z_bottom = float(path_pts[:, 2].min()) - 0.05 * float(np.ptp(cloud[:, 2]) or 1.0)
    extra = []
    title = 'End-effector path'
    for k, (curve, omegas) in enumerate(_ellipses(run)):
        rates = ', '.join(f'{o:.3g}' for o in omegas)
        color, dashes = ELLIPSE_STYLES[k % len(ELLIPSE_STYLES)]
        ax.plot(curve[:, 0], curve[:, 1], curve[:, 2], color=color, lw=0.9, ls=dashes,
                label=f'ellipse {k + 1} (\u03c9 = {rates} rad/s)')
    if planned is not None:
        p = planned.values['position']
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=PLANNED_COLOR, lw=1.3,
                label=f'planned ({planned.topic})')
        ax.plot(p[:, 0], p[:, 1], np.full(len(p), z_bottom), color='0.7', lw=0.7,
                label='planned, projected on the floor')
        if run.robot is not None:
            out = np.where((_outside_distance(run.robot, p) > 0.0)[:, None], p, math.nan)
            ax.plot(out[:, 0], out[:, 1], out[:, 2], color=OUTSIDE_COLOR, lw=2.2,
                    label='planned, outside the static workspace')
    if actual is not None:
        q = actual.values['position']
        ax.plot(q[:, 0], q[:, 1], q[:, 2], color=SIMULATED_COLOR, lw=0.8, ls=(0, (2, 2)),
                label=f'simulated ({actual.topic})')
    robot = run.robot
    if robot is not None:
        a = robot.anchors
        _prism(ax, robot, z_bottom)
        extra.append(Patch(facecolor='tab:cyan', edgecolor='teal', alpha=0.3,
                           label='static workspace (prism under the anchors)'))
        ax.scatter(a[:, 0], a[:, 1], a[:, 2], color='navy', s=40, depthshade=False,
                   label='anchors')
        for i, anchor in enumerate(a):
            ax.text(anchor[0], anchor[1], anchor[2], f'  A{i + 1}', color='navy')
        source = planned or actual
        p = source.values['position']
        good = np.all(np.isfinite(p), axis=1)
        outside = np.where(good, _outside_distance(robot, np.where(good[:, None], p, 0.0)),
                           -np.inf)
        k = int(np.argmax(outside))
        for i, anchor in enumerate(a):
            ax.plot(*zip(anchor, p[k]), color=CABLE_COLORS[i], lw=1.2,
                    label='cables at t = %.2f s' % source.t[k] if i == 0 else None)
        ax.scatter(*p[k], color='k', s=25, depthshade=False)
        share = float(np.mean(_outside_distance(robot, p[good]) > 0.0))
        title += (f': {100 * share:.0f}% of the {"planned" if planned else "simulated"} '
                  'samples are outside the static workspace')
        if outside[k] > 0.0:
            title += f'\n(cables drawn where it is farthest outside: {outside[k]:.2f} m)'
    ranges = np.ptp(cloud, axis=0)
    ranges = np.where(ranges > 0, ranges, 1.0)
    lo = cloud.min(axis=0)
    lo[2] = min(lo[2], z_bottom)
    ax.set_xlim(lo[0], lo[0] + ranges[0])
    ax.set_ylim(lo[1], lo[1] + ranges[1])
    ax.set_zlim(lo[2], cloud[:, 2].max())
    ax.set_box_aspect((ranges[0], ranges[1], cloud[:, 2].max() - lo[2]))
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    ax.set_title(title, fontsize=10)
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + extra, loc='upper left', fontsize=8, framealpha=0.9)
    ax.view_init(elev=22, azim=-60)
    return fig


# ---------------------------------------------------------------------------- Fig. 4

@dataclass
class OmegaRegion:
    """One cable's Omega_i: alpha w^2 + 2 beta w + gamma + g_x psi_ddot^2 <= 0."""

    alpha: float
    beta: float
    gamma: float
    g_x: float

    def value(self, x: Any, w: Any) -> Any:
        """Return the left-hand side of the inequality at (psi_ddot, w)."""
        return self.alpha * w * w + 2.0 * self.beta * w + self.gamma + self.g_x * x * x

    @property
    def bounded(self) -> bool:
        """Tell whether Omega_i is a non-empty ellipse (the paper's case, centre in the SEW)."""
        return self.alpha > 0.0 and self.g_x > 0.0 and self.beta ** 2 > self.alpha * self.gamma

    def outline(self, n: int = 400) -> Tuple[np.ndarray, np.ndarray]:
        """Return the boundary as a closed polygon (psi_ddot, w)."""
        root = math.sqrt(self.beta ** 2 - self.alpha * self.gamma)
        w_lo, w_hi = (-self.beta - root) / self.alpha, (-self.beta + root) / self.alpha
        w = w_lo + (w_hi - w_lo) * 0.5 * (1.0 - np.cos(np.linspace(0.0, math.pi, n)))
        x = self.half_width(w)
        return np.concatenate([x, -x[::-1]]), np.concatenate([w, w[::-1]])

    def half_width(self, w: Any) -> Any:
        """Return the largest |psi_ddot| inside Omega_i at w (0 outside its w range)."""
        q = self.alpha * np.asarray(w) ** 2 + 2.0 * self.beta * np.asarray(w) + self.gamma
        return np.sqrt(np.maximum(-q, 0.0) / self.g_x)


def omega_regions(robot: Robot, ev: co.EllipseVectors) -> List[OmegaRegion]:
    """Return the Omega_i of Sec. 5: gamma' = psi_ddot^2 (C_a^2 + D_a^2 - E_a^2) + gamma."""
    return [OmegaRegion(float(c.alpha), float(c.beta), float(c.gamma),
                        float(c.c_a ** 2 + c.d_a ** 2 - c.e_a ** 2))
            for c in co.cables(robot, ev)]


def frequency_change_figure(run: Run, data: dict, number: int) -> Any:
    """Draw the (psi_ddot, psi_dot^2) plane of one frequency change (Fig. 4)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    seg = segment_from_dict(data)
    scale = seg.scale0
    ev = co.EllipseVectors(tuple(seg.center0.tolist()), tuple((scale * seg.p_dc).tolist()),
                           tuple((scale * seg.p_ds).tolist()))
    regions = omega_regions(run.robot, ev)
    big_t, w_i, w_f = seg.duration, seg.omega0, seg.omega1
    law = get_frequency_law(seg.frequency_law)
    delta = w_f - w_i
    peak = abs(delta) * law.v_e / big_t
    xi = np.linspace(0.0, 1.0, 801)
    kin = seg.local(xi * big_t)
    gamma_x = delta * np.asarray(law.v(xi)) / big_t
    gamma_w = kin.psi_dot ** 2
    w_lo, w_hi = sorted((w_i * w_i, w_f * w_f))

    fig = _figure(9.0, 8.6)
    (ax,), holder = _with_legend_row(fig, [1.0], 0.16)
    handles = []
    corners = [(sx * peak, w) for sx in (-1.0, 1.0) for w in (w_lo, w_hi)]
    inside = True
    limits = []
    for i, region in enumerate(regions):
        color = CABLE_COLORS[i]
        if not region.bounded:
            handles.append(Line2D([], [], color=color, label=f'$\\Omega_{i + 1}$: not an '
                                  'ellipse (centre outside the static workspace?)'))
            inside = False
            continue
        x, w = region.outline()
        ax.fill(x, w, color=color, alpha=0.10, lw=0)
        ax.plot(x, w, color=color, lw=1.5)
        inside &= all(region.value(cx, cw) <= 0.0 for cx, cw in corners)
        x_i, x_f = float(region.half_width(w_i * w_i)), float(region.half_width(w_f * w_f))
        limits += [x_i, x_f]
        ax.plot([x_i, -x_i], [w_i * w_i] * 2, 's', color=color, mec='k', ms=6)
        ax.plot([x_f, -x_f], [w_f * w_f] * 2, 'o', color=color, mec='k', ms=6)
        handles.append(Line2D([], [], color=color, lw=1.5,
                              label=f'$\\Omega_{i + 1}$ (cable {i + 1})'))
    ax.add_patch(Rectangle((-peak, w_lo), 2.0 * peak, w_hi - w_lo, facecolor='0.55',
                           edgecolor='0.25', alpha=0.45, zorder=3))
    handles.append(Rectangle((0, 0), 1, 1, facecolor='0.55', edgecolor='0.25', alpha=0.45,
                             label=f'$R_\\psi$: $|\\ddot\\psi| \\leq$ {peak:.3g} rad/s$^2$ '
                                   f'(the peak for T = {big_t:.3g} s)'))
    ax.plot(gamma_x, gamma_w, color='k', lw=2.0, zorder=4)
    handles.append(Line2D([], [], color='k', lw=2.0, label=r'$\Gamma_\psi$: $(\ddot\psi(t), '
                          r'\dot\psi(t)^2)$ of the ' + f'{seg.frequency_law} law'))
    handles.append(Line2D([], [], ls='', marker='s', color='0.6', mec='k',
                          label=r'$\partial\Omega_i$ at $w = \omega_I^2$'))
    handles.append(Line2D([], [], ls='', marker='o', color='0.6', mec='k',
                          label=r'$\partial\Omega_i$ at $w = \omega_F^2$'))
    if limits:
        paper_max = min(limits)
        for sx in (-1.0, 1.0):
            ax.axvline(sx * paper_max, color='crimson', ls='--', lw=1.0)
        label = r'$\ddot\psi_{max}$ (eq. 31, $\tau_i > 0$) = ' + f'{paper_max:.3g} rad/s$^2$'
        preload = data.get('psi_ddot_max')
        if run.tension_min and isinstance(preload, (int, float)):
            label += f'\n(with the {run.tension_min:g} N preload: {preload:.3g} rad/s$^2$)'
        handles.append(Line2D([], [], color='crimson', ls='--', lw=1.0, label=label))
    for w, name, value in ((w_i * w_i, r'$\omega_I$', w_i), (w_f * w_f, r'$\omega_F$', w_f)):
        ax.axhline(w, color='0.4', lw=0.6, ls=':')
        ax.annotate(f'{name} = {value:.3g} rad/s', (0.5, w), xycoords=('axes fraction', 'data'),
                    xytext=(6, 3), textcoords='offset points', ha='left', fontsize=8,
                    color='0.2', zorder=6)
    ax.axvline(0.0, color='0.6', lw=0.6)
    x0, x1 = ax.get_xlim()
    ax.set_xlim(x0 - 0.04 * (x1 - x0), x1 + 0.04 * (x1 - x0))
    ax.set_xlabel(r'$\ddot\psi$ [rad/s$^2$]')
    ax.set_ylabel(r'$w = \dot\psi^2$ [rad$^2$/s$^2$]')
    mode = data.get('mode')
    how = {'exact': 'the shortest that keeps the tension margin over its tolerance window '
                    '(dense tension solve)',
           'bound': "the paper's bound", 'given': 'given by the request'}.get(mode, str(mode))
    verdict = 'inside' if inside else 'NOT inside'
    ax.set_title(f'Frequency change {number}: ' + r'$\omega$' + f' {w_i:.4g} \u2192 {w_f:.4g} '
                 f'rad/s in T = {big_t:.3g} s, starting at t = {seg.t_start:.3g} s\n'
                 r'$R_\psi$ is ' + verdict + r' $\Omega_1 \cap \Omega_2 \cap \Omega_3$ (the '
                 "paper's sufficient test for positive tensions)\n"
                 f'T is {how}', fontsize=10)
    holder.legend(handles=handles, loc='center', fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    _maybe_zoom(ax, fig, peak, w_lo, w_hi, gamma_x, gamma_w)
    return fig


def _maybe_zoom(ax: Any, fig: Any, peak: float, w_lo: float, w_hi: float,
                gamma_x: np.ndarray, gamma_w: np.ndarray) -> None:
    """Add an inset around R_psi when it is too small to read in the full plane."""
    from matplotlib.patches import Rectangle

    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    if 2.0 * peak > 0.08 * (x1 - x0) and w_hi - w_lo > 0.08 * (y1 - y0):
        return
    inset = ax.inset_axes([0.64, 0.62, 0.34, 0.34])
    inset.add_patch(Rectangle((-peak, w_lo), 2.0 * peak, w_hi - w_lo, facecolor='0.55',
                              edgecolor='0.25', alpha=0.45))
    inset.plot(gamma_x, gamma_w, color='k', lw=1.5)
    dx = max(peak, 1e-9) * 0.3
    dy = max(w_hi - w_lo, 1e-9) * 0.3
    inset.set_xlim(-peak - dx, peak + dx)
    inset.set_ylim(w_lo - dy, w_hi + dy)
    inset.tick_params(labelsize=7)
    inset.set_title(r'$R_\psi$ and $\Gamma_\psi$, zoomed', fontsize=8)
    ax.indicate_inset_zoom(inset, edgecolor='0.3')


# ---------------------------------------------------------------------------- check --plot

def check_plot(report: dict, robot: Robot, ellipse: Any, path: str | os.PathLike) -> str:
    """Draw a check report's admissible omega ranges per cable and overall; return the path."""
    from matplotlib.lines import Line2D

    out = Path(path)
    parent = out.parent if str(out.parent) else Path('.')
    if not parent.is_dir():
        raise InvalidInput('--plot', f'{out}: folder {parent} does not exist',
                           'a PNG path in an existing folder')
    if out.is_dir():
        raise InvalidInput('--plot', f'{out}: is a directory', 'a PNG file path')
    rows: List[Tuple[str, Optional[float], Optional[float], str]] = []
    for cable in report.get('cables', []):
        rows.append((f'cable {cable["cable"]}', cable['omega_min'], cable['omega_max'],
                     CABLE_COLORS[(cable['cable'] - 1) % 3]))
    rows.append(('all cables (eq. 27)', report.get('omega_min'), report.get('omega_max'),
                 '0.35'))
    if 'limited' in report:
        lim = report['limited']
        rows.append(('within the robot limits', lim.get('omega_min'), lim.get('omega_max'),
                     'tab:purple'))
    ends = [v for _, lo, hi, _ in rows for v in (lo, hi) if v is not None and math.isfinite(v)]
    for key in ('omega_n', 'omega'):
        if report.get(key) is not None:
            ends.append(report[key])
    span = (max(ends) if ends else 1.0) * 1.15

    fig = _figure(9.5, 2.0 + 0.55 * len(rows))
    (ax,), holder = _with_legend_row(fig, [1.0], 0.6 / len(rows))
    for k, (label, lo, hi, color) in enumerate(rows):
        y = len(rows) - 1 - k
        if lo is None or hi is None:
            why = 'no frequency meets every limit' if label.startswith('within') \
                else 'no frequency keeps this cable taut' if label.startswith('cable') \
                else 'no frequency keeps every cable taut'
            ax.text(0.01 * span, y, f'empty: {why}', va='center', fontsize=8, color='crimson')
            continue
        hi_shown = min(hi, span) if math.isfinite(hi) else span
        ax.barh(y, max(hi_shown - lo, span * 0.004), left=lo, height=0.55, color=color,
                alpha=0.75)
        ax.text(lo, y + 0.34, f'{lo:.4g}', ha='center', fontsize=7.5)
        ax.text(hi_shown, y + 0.34, f'{hi:.4g}' if math.isfinite(hi) else '\u221e',
                ha='center', fontsize=7.5)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows][::-1])
    handles = []
    if report.get('omega_n') is not None:
        ax.axvline(report['omega_n'], color='k', ls='--', lw=1.0)
        handles.append(Line2D([], [], color='k', ls='--',
                              label=r'$\omega_n$' + f' = {report["omega_n"]:.4g} rad/s'))
    if report.get('omega') is not None:
        ok = bool(report.get('feasible'))
        color = 'tab:green' if ok else 'crimson'
        ax.axvline(report['omega'], color=color, lw=2.0)
        text = f'requested \u03c9 = {report["omega"]:.4g} rad/s ' \
               f'({"feasible" if ok else "infeasible"})'
        if 'min_tension' in report:
            text += f', min tension {report["min_tension"]["value"]:.3g} N'
        handles.append(Line2D([], [], color=color, lw=2.0, label=text))
    lim = robot.limits
    if lim.active:
        parts = [f'tension_min {lim.tension_min:g} N']
        if math.isfinite(lim.tension_max):
            parts.append(f'tension_max {lim.tension_max:g} N')
        if math.isfinite(lim.cable_speed_max):
            parts.append(f'cable_speed_max {lim.cable_speed_max:g} m/s')
        handles.append(Line2D([], [], color='tab:purple', lw=6, alpha=0.75,
                              label='limits: ' + ', '.join(parts)))
    ax.set_xlim(0.0, span)
    ax.set_ylim(-0.6, len(rows) - 0.2)
    ax.set_xlabel(r'$\omega$ [rad/s]')
    center = ', '.join(f'{c:g}' for c in ellipse.center)
    title = f'Admissible frequencies of the ellipse centred at ({center}) m'
    reasons = report.get('reasons') or []
    if reasons:
        first = str(reasons[0].get('message', ''))
        title += '\n' + (first if len(first) <= 110 else first[:107] + '...')
    ax.set_title(title, fontsize=10)
    if handles:
        holder.legend(handles=handles, loc='center', fontsize=8, ncol=2)
    ax.grid(axis='x', alpha=0.3)
    try:
        fig.savefig(out, dpi=DPI)
    except OSError as err:
        raise InvalidInput('--plot', f'{out}: cannot write: {err.strerror}',
                           'a writable PNG path') from None
    return str(out)


# ---------------------------------------------------------------------------- CLI

def register_cli(sub: argparse._SubParsersAction) -> None:
    """Add the plot subcommand."""
    parser = sub.add_parser('plot', help='write PNG figures of a recorded run',
                            description='Write ' + ', '.join(FIGURES) + ' from a bag.')
    parser.add_argument('bag', help='rosbag2 MCAP bag directory or .mcap file')
    parser.add_argument('--out', default='.', metavar='DIR',
                        help='output directory, created if needed (default: .)')
    parser.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    """Run ``plot BAG --out DIR``: print the written paths; one-line errors, status 2."""
    try:
        written = plot_bag(args.bag, args.out)
    except (BagError, PlotError) as err:
        print(f'cspr-traj plot: error: {_one_line(err)}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except ImportError as err:  # matplotlib or the ROS 2 message packages
        print(f'cspr-traj plot: error: missing Python module {err.name or err}: install '
              'matplotlib and the ROS 2 Python packages to plot', file=sys.stderr)
        return EXIT_BAD_INPUT
    if not written:
        print(f'cspr-traj plot: error: {args.bag}: no figure could be made', file=sys.stderr)
        return EXIT_BAD_INPUT
    for path in written:
        print(path)
    return EXIT_OK


def _one_line(err: BaseException) -> str:
    text = str(err).strip() or type(err).__name__
    return ' '.join(text.split())
