"""
The QoS of every topic the nodes and tools publish or subscribe (msg_docs/interfaces.md).

A stream is reliable and volatile: each message is for the moment it was sent, so a reader
that joins late gets the next one, never an old one, and the depth is how far a reader may
fall behind. A latched topic (``~/status``, ``~/markers``) is reliable and transient-local: a
reader that joins late gets the last message at once.
"""

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy


def stream_qos(depth: int = 10) -> QoSProfile:
    """Return a reliable, volatile profile keeping ``depth`` messages."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def latched_qos(depth: int = 1) -> QoSProfile:
    """Return a reliable, transient-local profile keeping ``depth`` messages."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


STREAM_QOS = stream_qos()
# cable_trajectory: reliable, so a follower gets each trajectory whole; volatile, because a
# trajectory is a command for the moment it was sent: a follower that joins late must not be
# handed an old one (its plan may have been replaced since), it gets the next one within a
# trajectory period.
TRAJECTORY_QOS = stream_qos()
LATCHED_QOS = latched_qos()
# The drive's joint_states: 0.2 s at 500 Hz. A reliable writer repairs a lost datagram only
# while it still holds the sample, and the repair waits for a heartbeat (50 ms across hosts):
# depth 10 held 20 ms, and a recorder across a loaded link lost samples.
JOINT_STATES_QOS = stream_qos(100)
# joint_states for the follow watch: polled once a trajectory period, only the newest matters.
FOLLOW_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
# Slack events are rare and each matters: keep more of them for a slow reader.
EVENT_QOS = stream_qos(100)
