"""
Bad input at scale: a seeded, bounded fuzz of every entry point (issue 6, section 1).

Each entry point gets a few hundred generated inputs from one seed (``CSPR_FUZZ_SEED``,
default ``SEED`` below), so a failure replays exactly:

* ``cspr-traj check`` and ``plan`` request files, through ``cli.main`` in-process, with a
  sample run again as real processes (exit status, one stderr line, no traceback);
* the ``trajectory_generator`` node (stream_mode manual): hostile ``request.*`` values set
  in-process and through the parameter services, and Trigger calls in every phase; after
  each rejected request the plan and the future setpoints must be exactly as before;
* the ``winch_simulator`` node in lockstep: bad setpoint messages after a valid start, each
  ignored, counted by kind and without effect on the simulated state;
* ``cspr-traj replay`` and ``plot`` bag inputs: random bytes, real bags cut at random
  offsets, valid MCAP files with foreign content, empty files and directories.

Every input carries its expected outcome (rejected naming the field or the file, or, for a
well-formed extreme, any documented outcome but no crash). Run with ``-s`` for the figures
per entry point and in total; msg_docs/reliability.md quotes them.
"""

import gc
import os
from pathlib import Path
import random

from cspr_dynamic_traj.core.dynamics import cable_lengths, tensions
from cspr_dynamic_traj.requests import robot_from_file
from fuzz_rigs import (bad_setpoint, bag_problem, BASE_NS, cli_fuzz, CONFIG, enter_phase,
                       GeneratorRig, HEADER, infeasible_request, LAB_REQUEST, last_line,
                       make_bag_inputs, Motion, N_CHECK, N_PLAN, N_PROCESS, NAN, NS,
                       parameter_attack, PHASES, raw_param, refused, REST, run_cli, run_processes,
                       SEED, setpoint, SETPOINT_CLASSES, SimulatorRig, TALLIES, Tally, tally,
                       trigger_attack, trigger_class)
import numpy as np
import pytest


@pytest.fixture(scope='module', autouse=True)
def figures():
    """Print the figures of every entry point and the total once the module is done."""
    yield
    total = Tally('total')
    for t in TALLIES.values():
        for key in ('tried', 'rejected', 'handled', 'crashes', 'wrong'):
            setattr(total, key, getattr(total, key) + getattr(t, key))
    rows = '\n'.join(t.line() for t in TALLIES.values())
    print(f'\n\nfuzz figures (seed {SEED}; rejected = rejected as expected, handled = '
          f'well-formed extreme handled as documented)\n{HEADER}\n{rows}\n{total.line()}')


@pytest.fixture(scope='module')
def cli_results(tmp_path_factory):
    """Run the request-file fuzz of both commands once; the tests below judge it."""
    tmp_path = tmp_path_factory.mktemp('cli_fuzz')
    gc.collect()  # earlier tests' garbage is finalised now, not while a case records warnings
    return {'check': cli_fuzz(tmp_path, 'check', N_CHECK, 'cspr-traj check (in-process)'),
            'plan': cli_fuzz(tmp_path, 'plan', N_PLAN, 'cspr-traj plan (in-process)')}


def test_check_request_files(cli_results):
    """Every malformed check request: exit 2 naming the field or file, never a traceback."""
    tally('cspr-traj check (in-process)').check()


def test_plan_request_files(cli_results):
    """Every malformed plan request: exit 2 naming the field or file, never a traceback."""
    tally('cspr-traj plan (in-process)').check()


@pytest.mark.slow
def test_real_processes(cli_results, bag_inputs):
    """A sample of the inputs again as processes: same exit status, one stderr line for 2."""
    rng = random.Random(f'{SEED}-process')
    sample = []
    for command in ('check', 'plan'):
        runs = [r for r in cli_results[command] if r[1].rc in (0, 1, 2)]
        by_rc = {rc: [r for r in runs if r[1].rc == rc] for rc in (0, 1, 2)}
        for rc, share in ((2, 6), (1, 2), (0, 1)):
            sample += rng.sample(by_rc[rc], min(share, len(by_rc[rc])))
        raw = [r for r in runs if r[2].raw is not None and r[1].rc == 2]
        sample += rng.sample(raw, min(1, len(raw)))
    sample = sample[:N_PROCESS]
    bags = [(['replay', bag_inputs['random'], '--rate', '1000'], 2),
            (['replay', bag_inputs['cut'], '--rate', '1000'], 0),
            (['plot', bag_inputs['no_metadata'], '--out', bag_inputs['out']], 2)]
    results = run_processes([argv for argv, _, _ in sample] + [argv for argv, _ in bags])
    t = tally('cspr-traj (real processes)')
    expected = [(argv, outcome.rc) for argv, outcome, _ in sample] + bags
    for (argv, rc), (code, out, err) in zip(expected, results):
        t.tried += 1
        label = ' '.join(Path(a).name if os.sep in a else a for a in argv)
        cls = f'{argv[0]}, exit {rc} in-process'
        if 'Traceback' in err or code not in (0, 1, 2):
            t.bad(label, f'exit {code}: {last_line(err)[:200]}', crash=True, cls=cls)
        elif code != rc:
            t.bad(label, f'exit {code} in a process, {rc} in-process: {last_line(err)[:200]}',
                  cls=cls)
        elif code == 2 and argv[0] in ('check', 'plan') and \
                len([line for line in err.splitlines() if line.strip()]) != 1:
            t.bad(label, f'exit 2 with {len(err.splitlines())} stderr lines: {err[:300]!r}',
                  cls=cls)
        elif code == 2 and len([line for line in err.splitlines() if 'error:' in line]) != 1:
            t.bad(label, f'exit 2 without exactly one error line: {err[:300]!r}', cls=cls)
        else:
            t.ok(rejected=code != 0, cls=cls)
    t.check()


@pytest.fixture
def generator_rig():
    rig = GeneratorRig()
    yield rig
    rig.close()


def test_generator_requests_in_every_phase(generator_rig):
    """Hostile request.* values and triggers in every phase: refused, motion unchanged."""
    from rclpy.parameter import Parameter
    rig = generator_rig
    gen, client = rig.gen, rig.client
    rng = random.Random(f'{SEED}-generator')
    t = tally('trajectory_generator node')
    per_phase = 60
    phases: dict = {}
    for phase in PHASES:
        try:
            enter_phase(rig, phase)
        except AssertionError as err:  # a hostile request before got through
            t.bad(f'entering {phase}', str(err).splitlines()[0])
            break
        center = gen.core.plan.segments[-1].center1.tolist()
        omega = float(gen.core.plan.segments[-1].omega1)
        motion = Motion(gen, gen.plan_time() + gen.core.lead)
        for i in range(per_phase):
            t.tried += 1
            label = f'{phase} #{i}'
            cls = 'request.* value refused by the parameter callback'
            try:
                if rng.random() < 0.45:
                    label, problem = parameter_attack(rig, rng, label)
                else:
                    kind = rng.choice(('check', 'check', 'start', 'change_frequency',
                                       'rescale', 'move_center', 'stop'))
                    values, needles = infeasible_request(rng, kind, phase, center, omega)
                    cls = trigger_class(needles)
                    label += f' {kind} {values}'
                    problem = trigger_attack(rig, kind, values, needles)
            except Exception as err:  # noqa: B902 - anything escaping the executor is a crash
                t.bad(label, f'{type(err).__name__}: {err}'[:300], crash=True, cls=cls)
                continue
            change = motion.change(gen)
            if change:
                t.bad(label, f'motion changed: {change}', cls=cls)
                motion = Motion(gen, gen.plan_time() + gen.core.lead)  # flag it once
            elif problem:
                t.bad(label, problem, cls=cls)
            else:
                t.ok(cls=cls)
            phases[phase] = phases.get(phase, 0) + 1
    # Still alive: a well-formed check is answered and a stop is accepted after a start.
    ok, message = client.request('check', omega=2.6, **LAB_REQUEST)
    assert ok and message.startswith('feasible'), message
    gen.set_parameters([Parameter('request.omega', value=2.6)])
    print(f'\ngenerator requests per phase: {phases}')
    t.check()


def test_generator_other_parameters_and_protocol(generator_rig):
    """
    Writable non-request parameters and protocol-level hostility through the services.

    The contract: duration_mode is exact or bound, tension_margin >= 0; a request.*
    parameter cannot be undeclared; ~/stop is always allowed; a malformed parameter message
    must not end the executor's spin (it would end the node's process); a transition of
    5e-324 s (the smallest float) is as unsafe as one of 1e-300 s. The gaps this still
    finds (in ros/trajectory_generator.py and rclpy) are listed in msg_docs/reliability.md.
    """
    from rclpy.parameter import Parameter
    rig = generator_rig
    gen, client = rig.gen, rig.client
    t = tally('trajectory_generator (other params)')
    motion = Motion(gen, gen.plan_time() + gen.core.lead)
    checks = []
    for name, kind, value in (('duration_mode', 'string', 'fast'),
                              ('duration_mode', 'string', ''),
                              ('tension_margin', 'double', NAN),
                              ('tension_margin', 'double', -1.0),
                              ('duration_tolerance', 'double', 11.0),
                              ('tension_margin', 'string', 'x'),
                              ('mass', 'double', 3.0),
                              ('anchors', 'double_array', [0.0] * 9),
                              ('stream_mode', 'string', 'thread'),
                              ('request.bogus', 'double', 1.0)):
        checks.append((f'{name} = {value!r}', lambda n=name, k=kind, v=value:
                       refused(rig.raw_set([raw_param(n, k, v)])[0], n)))

    def not_set_keeps_the_request_interface() -> str:
        results = rig.raw_set([raw_param('request.center', 'not_set', None)])
        ok, reason = client.set_request(omega=2.6, **LAB_REQUEST)
        if not ok:
            return f'NOT_SET on request.center was {"accepted" if results[0][0] else "refused"}'\
                f'; after it every set_request fails: {reason}'
        return ''

    def bad_type_keeps_spinning() -> str:
        # rclpy's own parameter service raises on it; the nodes' main() spins with
        # spin.spin_events (spin_until_shutdown on the EventsExecutor), which drops that one
        # callback: check that set-up.
        from test_ros_generator import malformed_parameter_survives
        return malformed_parameter_survives()

    def stop_with_a_malformed_leftover() -> str:
        assert client.request('start', omega=2.6, **LAB_REQUEST)[0]
        rig.advance(gen.core.plan.end_time + 0.5)
        gen.set_parameters([Parameter('request.amplitude', value=[-1.0, 0.0, 0.0])])
        success, message = client.trigger('stop')
        client.request('stop')  # clean up whatever happened
        return '' if success else f'stop refused: {message.splitlines()[0][:200]}'

    for label, check in checks:
        t.tried += 1
        problem = check()
        change = motion.change(gen)
        if problem or change:
            t.bad(label, problem or f'motion changed: {change}', cls=label)
        else:
            t.ok(cls=label)

    def no_instant_frequency_change() -> str:
        rig.advance(gen.core.plan.end_time + 0.5)
        assert client.request('start', omega=2.6, **LAB_REQUEST)[0]
        rig.advance(gen.core.plan.end_time + 0.5)
        before = Motion(gen, gen.plan_time() + gen.core.lead)
        success, message = client.request('change_frequency', omega=2.4, duration=5e-324)
        change = before.change(gen)
        client.request('stop')
        rig.advance(gen.core.plan.end_time + 0.5)
        if success:
            return f'accepted ({change}): {message.splitlines()[0][:200]}'
        return ''

    for label, check, crash in (('stop while request.amplitude is malformed',
                                 stop_with_a_malformed_leftover, False),
                                ('change_frequency with duration 5e-324 s',
                                 no_instant_frequency_change, False),
                                ('ParameterValue type 99', bad_type_keeps_spinning, True),
                                ('NOT_SET request.center', not_set_keeps_the_request_interface,
                                 False)):
        t.tried += 1
        problem = check()
        if problem:
            t.bad(label, problem, crash=crash, cls=label)
        else:
            t.ok(rejected=not label.startswith('stop while'), cls=label)
    ok, message = client.trigger('check')
    assert message, 'the generator no longer answers'
    t.check()


@pytest.fixture
def simulator_rig():
    rig = SimulatorRig()
    yield rig
    rig.close()


def test_simulator_bad_setpoints(simulator_rig):
    """After a valid start every bad setpoint is ignored, counted by kind, state unchanged."""
    rig = simulator_rig
    rng = random.Random(f'{SEED}-simulator')
    robot = robot_from_file(str(CONFIG / 'lab_robot.yaml'))
    rho = cable_lengths(robot, REST).tolist()
    tau = tensions(robot, REST, np.zeros(3)).tolist()
    t = tally('winch_simulator node')
    # Before the start: lengths that meet nowhere, or overflow when squared, are refused.
    for lengths in ([0.1, 0.1, 0.1], [1e308, 1e308, 1e308], [1e-308, 1e-308, 1e-308],
                    [1e200, 1e200, 1e200], [100.0, 0.1, 0.1]):
        t.tried += 1
        label = f'initial lengths {lengths}'
        cls = 'first setpoint: lengths that meet nowhere or overflow (1e308)'
        try:
            rig.send(setpoint(BASE_NS - NS, lengths))
        except Exception as err:  # noqa: B902 - anything escaping the executor is a crash
            t.bad(label, f'{type(err).__name__}: {err}', crash=True, cls=cls)
            continue
        if rig.sim.running:
            t.bad(label, f'started at {rig.sim.stats()["start_position"]} m', cls=cls)
            rig.close()
            rig = SimulatorRig()  # that one is spoilt; the rest needs a fresh simulator
        else:
            t.ok(cls=cls)
    sim = rig.sim
    period = int(round(NS / sim.control_rate))
    ea = sim.cable.ea
    stamp = BASE_NS
    rig.send(setpoint(stamp, rho, tau=tau))
    assert sim.running, sim.diagnostic_status().message
    kinds: dict = {}
    for i in range(320):
        stamp += period
        rig.send(setpoint(stamp, rho, tau=tau))  # the stream goes on between bad ones
        kind, label, msg = bad_setpoint(rng, stamp + period, stamp, rho, tau, ea)
        label = f'#{i} {label}'
        t.tried += 1
        before, bad_before = rig.state(), sim.bad.count
        kinds_before = dict(sim.bad.kinds)
        cls = SETPOINT_CLASSES[kind]
        try:
            rig.send(msg)
        except Exception as err:  # noqa: B902 - anything escaping the executor is a crash
            t.bad(label, f'{type(err).__name__}: {err}'[:300], crash=True, cls=cls)
            continue
        after = rig.state()
        counted = {k: v - kinds_before.get(k, 0) for k, v in sim.bad.kinds.items()
                   if v != kinds_before.get(k, 0)}
        if sim.bad.count != bad_before + 1:
            t.bad(label, f'not counted as bad (accepted: {after[4] - before[4]})', cls=cls)
        elif counted != {kind: 1}:
            t.bad(label, f'counted as {counted}, expected {kind}', cls=cls)
        elif after != before:
            t.bad(label, 'the simulated state changed', cls=cls)
        else:
            t.ok(cls=cls)
            kinds[kind] = kinds.get(kind, 0) + 1
    # Alive and still following: more valid setpoints are accepted, the state is finite.
    accepted = sim.commands_accepted
    for _ in range(20):
        stamp += period
        rig.send(setpoint(stamp, rho, tau=tau))
    assert sim.commands_accepted == accepted + 20
    assert np.all(np.isfinite(sim.sim.position)) and np.all(np.isfinite(sim.sim.tensions))
    status = {kv.key: kv.value for kv in sim.diagnostic_status().values}
    assert status['bad commands'] == str(sim.bad.count)
    print(f'\nbad setpoints by kind: {dict(sorted(sim.bad.kinds.items()))}')
    t.check()


@pytest.fixture(scope='module')
def bag_inputs(tmp_path_factory):
    """Build the hostile bag inputs once (the process sample reuses some of them)."""
    return make_bag_inputs(tmp_path_factory.mktemp('bag_fuzz'))


def test_bag_files_replay_and_plot(bag_inputs):
    """Bag inputs: one error line naming the file, exit 2; a cut recording: the warning."""
    t_replay, t_plot = tally('cspr-traj replay'), tally('cspr-traj plot')
    plotted_cuts = 0
    for label, path, expect, count, cls in bag_inputs['cases']:
        for command, t in (('replay', t_replay), ('plot', t_plot)):
            if command == 'plot' and expect == 'warning':
                if plotted_cuts >= 2:
                    continue  # figures take a second each: two cut bags are enough
                plotted_cuts += 1
            if command == 'replay' and expect == 'plot-error':
                continue  # a valid ROS bag: replaying it is right
            # --force: no watch for live publishers first (4-8 s of discovery per replay, on
            # a domain where none publishes; test_bag_cli covers it): the bags are fuzzed here.
            argv = [command, str(path)] + (['--rate', '1000', '--force'] if command == 'replay'
                                           else ['--out', bag_inputs['out']])
            outcome = run_cli(argv)
            t.tried += 1
            problem = bag_problem(command, outcome, path, expect, count)
            if problem:
                t.bad(f'{label} ({path.name})', problem, crash=problem.startswith('crash'),
                      cls=cls)
            else:
                t.ok(rejected=outcome.rc != 0, cls=cls)
    t_replay.check()
    t_plot.check()
