"""Simulated winch driver: cable and point-mass physics (ROS-free)."""

from cspr_dynamic_traj.sim.physics import CableParams
from cspr_dynamic_traj.sim.physics import ServoParams
from cspr_dynamic_traj.sim.physics import SimStats
from cspr_dynamic_traj.sim.physics import SlackDetector
from cspr_dynamic_traj.sim.physics import SlackEvent
from cspr_dynamic_traj.sim.physics import static_tensions
from cspr_dynamic_traj.sim.physics import WinchSimulator

__all__ = [
    'CableParams',
    'ServoParams',
    'SimStats',
    'SlackDetector',
    'SlackEvent',
    'static_tensions',
    'WinchSimulator',
]
