"""The ``hosts`` bench section (issue 13): command-topic latency on one host, across hosts."""

from cspr_dynamic_traj import hosts as nethosts
from cspr_dynamic_traj.bench import hosts as bench_hosts
from cspr_dynamic_traj.bench.harness import Context
import pytest


@pytest.mark.slow
def test_hosts_section_measures_both_command_topics_here_on_one_host_and_across(capsys):
    """Quick section: each run took ~all of both streams in its window; a table beside."""
    ok, why = nethosts.namespaces_supported()
    if not ok:
        pytest.skip(f'test hosts need network namespaces: {why}')
    report = bench_hosts.run(Context(quick=True, text=True))
    text = capsys.readouterr().out
    runs = {r['run']: r for r in report['runs']}
    assert list(runs) == [label for label, _, _ in bench_hosts.RUNS]  # localhost first
    window = report['window_s']
    for run in runs.values():
        assert not run['not_published'], run
        setpoints = run['topics']['/cspr/cable_setpoints']
        trajectories = run['topics']['/cspr/cable_trajectory']
        # Measured across its window, not a rate target: a generator on a loaded CI host
        # skips late ticks (65 % of them arrived once), and the stream section times them.
        assert setpoints['count'] >= 0.5 * report['rate_hz'] * window, run
        assert trajectories['count'] >= 0.5 * 20.0 * window, run
        for fig in (setpoints, trajectories):
            assert 0 < fig['p50_ms'] <= fig['p99_ms'] <= fig['max_ms'], run
    across = runs['across hosts (udp, veth)']
    assert across['generator_host'] == 'planner' and across['simulator_host'] == 'drive'
    # each trajectory holds 0.5 s of the 1 kHz grid (501 points, 52 kB) and a tail
    count = across['topics']['/cspr/cable_trajectory']['count']
    assert across['veth_bytes_planner_to_drive'] > 52_000 * count
    assert runs['one host (udp)']['veth_bytes_planner_to_drive'] is None
    table = text[text.index('p50 / p99 ms'):].splitlines()
    assert [line.split()[0] for line in table[1:3]] == ['cable_trajectory', 'cable_setpoints']
    print(f'\nbench hosts (quick):\n{text}')
