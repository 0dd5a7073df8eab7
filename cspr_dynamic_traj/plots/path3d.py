"""``path3d.png``: the paths, anchors, cables, static workspace and ellipses (Fig. 6)."""

import math
from typing import Any, List, Tuple

import numpy as np

from .canvas import CABLE_COLORS, figure, OUTSIDE_COLOR, PLANNED_COLOR, SIMULATED_COLOR
from .runs import Run
from ..core.robot import Robot

ELLIPSE_STYLES = (('k', (0, (3, 3))), ('0.35', (0, (6, 2, 1, 2))), ('k', (0, (1, 2))))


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

    fig = figure(9.5, 8.5)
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
