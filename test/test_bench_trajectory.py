"""The fail-safe stream's cost figures: what bench_trajectory measures is what it says."""

from conftest import new_domain_id
from cspr_dynamic_traj.bench import trajectory as bench_trajectory
import pytest


def test_costs_measure_a_tail_and_a_message_of_the_lab_ellipse():
    """Tail, message and stop costs are measured; points and errors are the stream's own."""
    out = bench_trajectory.costs('config/lab_robot.yaml', repeats=10, domain_id=new_domain_id())
    for key in ('accept_start_ms', 'stop_planning_ms', 'tail_ms', 'build_ms', 'encode_ms',
                'publish_ms'):
        assert out[key] > 0.0, key
    assert out['message_ms'] == pytest.approx(out['build_ms'] + out['encode_ms']
                                              + out['publish_ms'])
    assert out['points_median'] > 501 and out['tail_points_median'] > 10
    assert all(10.0 <= s <= 200.0 for s in out['tail_spacing_ms'])
    assert out['worst_length_error_um'] <= 50.0 and out['worst_tension_error_percent'] <= 1.0
    assert out['message_bytes_median'] > 40 * out['points_median']


@pytest.mark.slow
def test_generator_cpu_runs_both_topics_at_1_khz():
    """A real generator process: both topics arrive at their rates; the CPU is measured."""
    out = bench_trajectory.generator_cpu('config/lab_robot.yaml', window_s=5.0,
                                         domain_id=new_domain_id())
    print(out)
    assert 0.0 < out['cpu_percent'] < 100.0
    assert out['setpoints_per_s'] > 500.0 and out['trajectories_per_s'] > 10.0
