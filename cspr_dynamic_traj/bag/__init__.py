"""
Record runs to rosbag2 (MCAP) bags and replay them through ROS 2.

The writer, reader and schema/QoS helpers import without rclpy; only the
ROS adapters (``RunRecorder``, ``Replayer``) and ``deserialize`` need it.
"""

from cspr_dynamic_traj.bag.errors import BagError
from cspr_dynamic_traj.bag.reader import open_bag
from cspr_dynamic_traj.bag.recorder import Recorder
from cspr_dynamic_traj.bag.writer import BagWriter

__all__ = ['BagError', 'BagWriter', 'Recorder', 'open_bag']
