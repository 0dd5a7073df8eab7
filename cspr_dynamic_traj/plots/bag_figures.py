"""``plot_bag``: every figure of a recorded run written into a folder, or why not."""

import os
import sys
from typing import Any, Callable, List, Optional, Tuple

from .canvas import prepare_out_dir, save
from .frequency_change import frequency_change_figure
from .lengths import lengths_figure
from .path3d import path3d_figure
from .runs import read_run, Run
from .tensions import tensions_figure

FIGURES = ('tensions.png', 'path3d.png', 'lengths.png', 'frequency_change_<n>.png')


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
        written.append(save(made, out / name))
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
        written.append(save(fig, out / f'frequency_change_{number}.png'))
    if notes is None:
        for line in said:
            print(f'cspr-traj plot: {line}', file=sys.stderr)
    else:
        notes.extend(said)
    return written
