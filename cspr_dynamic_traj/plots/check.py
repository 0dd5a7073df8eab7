"""The figure of ``cspr-traj check --plot``: admissible frequency ranges per cable."""

import math
import os
from pathlib import Path
from typing import Any, List, Optional, Tuple

from .canvas import CABLE_COLORS, DPI, figure, with_legend_row
from ..core.errors import InvalidInput
from ..core.robot import Robot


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

    fig = figure(9.5, 2.0 + 0.55 * len(rows))
    (ax,), holder = with_legend_row(fig, [1.0], 0.6 / len(rows))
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
