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

A figure whose topics are missing is skipped with a note saying why. ``check_plot`` draws
the admissible frequency ranges of a ``cspr-traj check`` report.

Modules: ``runs`` decodes a bag into a ``Run`` (streams on one time axis, the status
segments and robot); ``canvas`` holds what every figure is drawn with; ``tensions``,
``lengths``, ``path3d``, ``frequency_change`` and ``check`` draw one figure each;
``bag_figures`` writes a run's figures; ``command`` is the ``plot`` subcommand. A new
figure of a run is a module with a ``<name>_figure(run)`` returning a figure or the reason
it cannot be drawn, listed in ``bag_figures.plot_bag``.
"""

from .bag_figures import FIGURES, plot_bag
from .canvas import PlotError, prepare_out_dir
from .check import check_plot
from .command import register_cli, run_cli
from .frequency_change import frequency_change_figure
from .lengths import lengths_figure
from .path3d import path3d_figure
from .runs import (commanded, DEFAULT_NAMESPACE, find_topics, JOINT_STATE, JOINT_TRAJECTORY,
                   merge_segments, planned_stream, POINT_STAMPED, read_run, Run,
                   segment_from_dict, Stream, STRING, TOPICS)
from .tensions import tensions_figure

__all__ = [
    'check_plot', 'commanded', 'DEFAULT_NAMESPACE', 'FIGURES', 'find_topics',
    'frequency_change_figure', 'JOINT_STATE', 'JOINT_TRAJECTORY', 'lengths_figure',
    'merge_segments', 'path3d_figure', 'planned_stream', 'plot_bag', 'PlotError',
    'POINT_STAMPED', 'prepare_out_dir', 'read_run', 'register_cli', 'run_cli', 'Run',
    'segment_from_dict', 'Stream', 'STRING', 'TOPICS', 'tensions_figure',
]
