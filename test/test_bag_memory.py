"""Recorder memory stays bounded over a long run (simulated time, no ROS graph)."""

from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.memcheck import joint_state_cdr
from cspr_dynamic_traj.bag.memcheck import simulate_run
from cspr_dynamic_traj.bag.reader import deserialize
from cspr_dynamic_traj.bag.reader import open_bag

ensure_ament_prefix_path()


def test_hand_built_joint_state_is_valid_cdr():
    msg = deserialize('sensor_msgs/msg/JointState',
                      joint_state_cdr(1_700_000_000_250_000_000, (1.0, -2.0, 3.5)))
    assert msg.name == ['cable_1', 'cable_2', 'cable_3'] and msg.header.frame_id == 'world'
    assert list(msg.position) == [1.0, -2.0, 3.5] and list(msg.effort) == []
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_700_000_000, 250_000_000)


def test_one_simulated_minute_at_1khz_keeps_memory_flat(tmp_path):
    # A full 10 minutes (python -m cspr_dynamic_traj.bag.memcheck) takes ~50 s under
    # tracemalloc; one minute already has 60 one-second chunks and shows the trend.
    result = simulate_run(str(tmp_path / 'long'), minutes=1.0, rate_hz=1000.0,
                          sample_every=20_000)
    heap = [traced for _, traced, _ in result['samples']]
    print(f'traced heap per 20k messages: {[h // 1024 for h in heap]} KiB, '
          f"peak {result['traced_peak_bytes'] / 2**20:.2f} MiB")
    assert result['traced_peak_bytes'] < 8 * 2**20
    # Only one small chunk-index entry per flushed chunk may accumulate (~20 chunks here).
    assert heap[-1] - heap[1] < 64 * 1024
    with open_bag(tmp_path / 'long') as bag:
        assert bag.indexed and bag.message_count == 60_000
