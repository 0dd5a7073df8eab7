"""``tensions.png``: planned and simulated tensions per cable, phases and limits (Figs. 3, 5)."""

import math
from typing import Any

import numpy as np

from .canvas import CABLE_COLORS, figure, headroom, phase_marks, time_range, with_legend_row
from .runs import planned_stream, Run

CLIP_RATIO = 2.0  # simulated tensions above this times the planned peak are cut off


def tensions_figure(run: Run) -> Any:
    """Draw planned and simulated tensions (Figs. 3 and 5), or return why not."""
    planned, planned_label = planned_stream(run, 'effort')
    simulated = run.stream('measured', 'effort')
    if planned is None and simulated is None:
        return (f'no tensions: none of {run.topic("setpoints")}, {run.topic("trajectory")} '
                f'and {run.topic("measured")} carries effort values')
    from matplotlib.lines import Line2D

    fig = figure(11.0, 5.8)
    (ax,), holder = with_legend_row(fig, [1.0], 0.1)
    t_lo, t_hi = time_range([planned, simulated])
    phase_marks(ax, run, t_lo, t_hi)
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
    headroom(ax)
    ax.set_xlabel(run.time_label)
    ax.set_ylabel('cable tension [N]')
    ax.set_title('Cable tensions: planned and simulated, with the phases of the run')
    holder.legend(handles=handles, loc='center', fontsize=8, ncol=4)
    ax.grid(alpha=0.3)
    return fig
