"""The ``hosts`` bench section (issue 13): command-topic latency on one host, across hosts."""

from cspr_dynamic_traj import bench_hosts
from cspr_dynamic_traj import hosts as nethosts
from cspr_dynamic_traj.bench import Context
import pytest


@pytest.mark.slow
def test_hosts_section_measures_setpoints_on_one_host_and_across():
    """Quick section: every run took ~all setpoints in its window, the cross run crossed."""
    ok, why = nethosts.namespaces_supported()
    if not ok:
        pytest.skip(f'test hosts need network namespaces: {why}')
    report = bench_hosts.run(Context(quick=True, text=True))
    runs = {r['run']: r for r in report['runs']}
    assert set(runs) == {label for label, _, _ in bench_hosts.RUNS[1:]}
    for run in runs.values():
        setpoints = run['topics']['/cspr/cable_setpoints']
        assert setpoints['count'] >= 0.8 * report['rate_hz'] * report['window_s'], run
        assert 0 < setpoints['p50_ms'] <= setpoints['p99_ms'] <= setpoints['max_ms'], run
        # Whatever else is measured was published; the rest is named as not published.
        assert set(run['topics']) | set(run['not_published']) == set(bench_hosts.COMMAND_TOPICS)
    across = runs['across hosts (udp, veth)']
    assert across['generator_host'] == 'planner' and across['simulator_host'] == 'drive'
    count = across['topics']['/cspr/cable_setpoints']['count']
    assert across['veth_bytes_planner_to_drive'] > 100 * count
    assert runs['one host (udp)']['veth_bytes_planner_to_drive'] is None
    print(f'\nbench hosts (quick): {report}')
