"""
``cspr-traj bench``: speed of the closed-form core and of the transition planners.

Every figure comes from the run that prints it; only the targets are constants. The machine
is assumed shared and noisy, so each figure is a median over repetitions and each ratio is
formed from figures of the same run.

Extension point: ``sections.SECTIONS`` lists ``(name, function)`` pairs run in order, one module
each (``core``, ``transitions``, ``stream``, ``hosts``, ``faults``; ``trajectory`` measures
the fail-safe stream's costs for ``faults`` and on its own). A section function takes a
``harness.Context`` and returns a JSON-ready dict of its figures (``harness`` says how it
prints and records targets); a section that cannot run here (say rclpy is missing) raises
``SectionSkipped`` with the reason. Sections never import each other: what several share
is in ``common`` (the lab ellipse, domains, signals), ``procfs`` (CPU counters),
``timing``, ``examples`` and ``reference`` (the brute force). The exit code is 0 when every
recorded target passes, 1 otherwise.
"""
