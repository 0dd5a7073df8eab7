"""``lengths.png``: planned and measured cable lengths, and measured minus planned."""

import math
from typing import Any

import numpy as np

from .canvas import CABLE_COLORS, figure, headroom, phase_marks, time_range, with_legend_row
from .runs import planned_stream, Run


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
    fig = figure(11.0, 7.3 if both else 5.3)
    axes, holder = with_legend_row(fig, [2.2, 1.0] if both else [1.0],
                                   0.12 if both else 0.08)
    ax = axes[0]
    t_lo, t_hi = time_range([planned, measured])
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
        phase_marks(axis, run, t_lo, t_hi, labels=k == 0)
        axis.grid(alpha=0.3)
    headroom(ax)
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
