"""
Cable trajectories built from the analytic core's plan, as the generator will send them.

Each message holds the plan on a control grid from its first point, then optionally a
coarser tail to the end of the plan (which ends at rest): what ``cable_trajectory`` carries
(see msg_docs/interfaces.md), built here without the generator.
"""

from pathlib import Path
from typing import Optional, Sequence

from cspr_dynamic_traj.core import plan as core_plan
from cspr_dynamic_traj.requests import load_request
from cspr_dynamic_traj.ros import trajectory_cdr
from cspr_dynamic_traj.sim.follower import Points
import numpy as np

LAB_CHECK = str(Path(__file__).resolve().parents[1] / 'config' / 'lab_check.yaml')
NS = 1_000_000_000
NAMES = ('cable_1', 'cable_2', 'cable_3')


def cable_accelerations(anchors: np.ndarray, p: np.ndarray, v: np.ndarray,
                        a: np.ndarray) -> np.ndarray:
    """Return d2 rho_i / dt2 = (|v|^2 + d . a - rho_dot^2) / rho, d = p - a_i, shape (n, 3)."""
    d = p[:, None, :] - anchors[None, :, :]
    rho = np.linalg.norm(d, axis=-1)
    rate = np.einsum('nij,nj->ni', d, v) / rho
    return (np.einsum('nj,nj->n', v, v)[:, None] + np.einsum('nij,nj->ni', d, a)
            - rate ** 2) / rho


def lab_plan(steps: Optional[list] = None):
    """Return the lab robot and its plan of ``steps`` (default: start, stop) on the lab ellipse."""
    request = load_request(LAB_CHECK)
    robot = request['robot']
    steps = [{'start': {}}, {'stop': {}}] if steps is None else steps
    return robot, core_plan.plan_sequence(robot, request['ellipse'], request['omega'], steps)


def plan_points(robot, plan, times: Sequence[float]) -> dict:
    """Return the plan at plan times [s]: rho, rate, acc, tau (each (n, 3)) and p."""
    s = plan.sample(np.asarray(times, dtype=float))
    return {'t': np.asarray(times, dtype=float), 'p': s.p, 'rho': s.rho, 'rate': s.rho_dot,
            'acc': cable_accelerations(robot.anchors, s.p, s.v, s.a), 'tau': s.tau}


def message_times(start: float, horizon: float, rate: float, tail_step: float,
                  end: Optional[float]) -> np.ndarray:
    """Return plan times: a grid of ``rate`` over the horizon, then every tail_step to end."""
    grid = start + np.arange(int(round(horizon * rate)) + 1) / rate
    if end is None or end <= grid[-1]:
        return grid
    tail = np.arange(grid[-1] + tail_step, end, tail_step)
    return np.concatenate([grid, tail, [end]])


def encode(stamp_ns: int, values: dict, names: Sequence[str] = NAMES,
           frame_id: str = 'world') -> bytes:
    """Return CDR bytes of a JointTrajectory of these plan values, first point at stamp_ns."""
    t = values['t']
    offsets = np.round((t - t[:1].sum()) * NS).astype(np.int64)
    return trajectory_cdr.encode(stamp_ns, frame_id, list(names), offsets, values['rho'],
                                 values['rate'], values['acc'], values['tau'])


def message(robot, plan, stamp_ns: int, start: float, horizon: float = 0.5,
            rate: float = 1000.0, tail_step: Optional[float] = 0.02) -> bytes:
    """Return the message the generator would send at plan time ``start``, stamped stamp_ns."""
    end = None if tail_step is None else plan.end_time
    times = message_times(start, horizon, rate, tail_step or 1.0, end)
    return encode(stamp_ns, plan_points(robot, plan, times))


def points(values: dict, t0_ns: int) -> Points:
    """Return plan values as follower Points, the plan time 0 at t0_ns."""
    t_ns = t0_ns + np.round(values['t'] * NS).astype(np.int64)
    return Points(t_ns, values['rho'], values['rate'], values['acc'], values['tau'])
