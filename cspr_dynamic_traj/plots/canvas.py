"""
What every figure is drawn with: colours, an Agg figure, a legend row, the phases of a run.

matplotlib is imported only when a figure is drawn, and only through its Agg canvas: no
display and no pyplot state.
"""

import math
import os
from pathlib import Path
import tempfile
from typing import Any, Optional, Sequence, Tuple

from .runs import Run, Stream

CABLE_COLORS = ('tab:blue', 'tab:orange', 'tab:green')
PLANNED_COLOR, OUTSIDE_COLOR, SIMULATED_COLOR = 'tab:purple', 'crimson', 'saddlebrown'
DPI = 110


class PlotError(ValueError):
    """A figure cannot be written; the message is one line naming the path."""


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


def figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout='constrained')
    FigureCanvasAgg(fig)
    return fig


def with_legend_row(fig: Any, ratios: Sequence[float], legend: float) -> Tuple[list, Any]:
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


def save(fig: Any, path: Path) -> str:
    try:
        fig.savefig(path, dpi=DPI)
    except OSError as err:
        raise PlotError(f'{path}: cannot write figure: {err.strerror}') from None
    return str(path)


def phase_marks(ax: Any, run: Run, t_lo: float, t_hi: float, labels: bool = True) -> None:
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


def headroom(ax: Any, fraction: float = 0.28) -> None:
    """Leave room above the data for the phase names."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + fraction * (hi - lo))


def time_range(streams: Sequence[Optional[Stream]]) -> Tuple[float, float]:
    found = [s.t for s in streams if s is not None and s.t.size]
    return min(float(t[0]) for t in found), max(float(t[-1]) for t in found)
