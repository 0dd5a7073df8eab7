"""
The rigs of test_fuzz.py: seeded input generators, the tally, the node harnesses.

Request-file cases (``request_cases``, the corpus and the plan steps), the in-process CLI
run and its judge, the generator and simulator rigs (one rclpy context each, spun
in-process), hostile parameters and setpoints, and the bag inputs. Every input carries
its expected outcome; the tests in test_fuzz.py run them and check the tallies.
"""

import contextlib
import copy
from dataclasses import dataclass, field
import datetime
import io
import json
import math
import os
from pathlib import Path
import random
import re
import subprocess
import traceback
from typing import Callable, List, Optional, Tuple
import warnings

from conftest import child_env, new_domain_id, spin_until
from cspr_dynamic_traj import cli
from cspr_dynamic_traj.bag import qos as bag_qos
from cspr_dynamic_traj.bag.ament_env import ensure_ament_prefix_path
from cspr_dynamic_traj.bag.memcheck import joint_state_cdr
from cspr_dynamic_traj.bag.writer import BagWriter
from cspr_dynamic_traj.processes import cli_command
import numpy as np
import yaml

ensure_ament_prefix_path()

SEED = int(os.environ.get('CSPR_FUZZ_SEED', '6001'))
ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
NAN, INF = float('nan'), float('inf')
HUGE_INT = 10 ** 400  # a YAML integer that no float holds
NONFINITE = (NAN, INF, -INF)
JUNK = ('abc', '', [], {}, {'x': 1}, True, False, b'\x00\xff', datetime.date(2020, 1, 1),
        {1, 2}, [[[[1.0]]]])
N_CHECK, N_PLAN = 600, 420  # request files per command
N_PROCESS = 20  # of them run again as real processes


# ---------------------------------------------------------------------------- the figures

@dataclass
class Tally:
    """What one entry point did with its inputs."""

    name: str
    tried: int = 0
    rejected: int = 0  # rejected as expected: refused, exit 1/2, ignored and counted
    handled: int = 0  # well-formed extremes handled as documented
    crashes: int = 0  # an exception escaped, or a process would die
    wrong: int = 0  # accepted malformed input, unclear message, changed motion, ...
    problems: List[str] = field(default_factory=list)
    classes: dict = field(default_factory=dict)  # class -> [tried, rejected, handled, failed]

    def ok(self, rejected: bool = True, cls: str = '') -> None:
        if rejected:
            self.rejected += 1
        else:
            self.handled += 1
        self._count(cls, 1 if rejected else 2)

    def bad(self, label: str, why: str, crash: bool = False, cls: str = '') -> None:
        if crash:
            self.crashes += 1
        else:
            self.wrong += 1
        self._count(cls, 3)
        if len(self.problems) < 60:
            self.problems.append(f'{label}: {why}')

    def _count(self, cls: str, column: int) -> None:
        row = self.classes.setdefault(cls or 'other', [0, 0, 0, 0])
        row[0] += 1
        row[column] += 1

    def line(self) -> str:
        return (f'{self.name:<34}{self.tried:>7}{self.rejected:>10}{self.handled:>9}'
                f'{self.crashes:>9}{self.wrong:>7}')

    def check(self) -> None:
        print(f'\nfuzz seed {SEED}: {HEADER}\n{self.line()}')
        print(f'    {"by input class":<76}{"tried":>6}{"rejected":>9}{"handled":>8}'
              f'{"failed":>7}')
        for cls, row in sorted(self.classes.items()):
            print(f'    {cls:<76}' + ''.join(f'{n:>{w}}' for n, w in zip(row, (6, 9, 8, 7))))
        for problem in self.problems:
            print(f'  {problem}')
        assert not self.problems, f'{self.name}: {self.crashes} crashes, {self.wrong} wrong ' \
            'outcomes:\n' + '\n'.join(self.problems)


HEADER = f'{"entry point":<34}{"tried":>7}{"rejected":>10}{"handled":>9}{"crashes":>9}' \
         f'{"wrong":>7}'
TALLIES: dict = {}


def tally(name: str) -> Tally:
    return TALLIES.setdefault(name, Tally(name))


def last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1] if lines else ''


# ---------------------------------------------------------------------- request files

LAB_ROBOT = {'anchors': [[1.6, 0.0, 3.0], [-0.8, 1.4, 2.9], [-0.8, -1.4, 3.1]], 'mass': 2.0,
             'gravity': 9.81, 'tension_min': 2.0, 'tension_max': 200.0, 'cable_speed_max': 4.0}
LAB_ELLIPSE = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
               'phase': [0.0, 1.5707963267948966, 0.6]}
FIG2_ROBOT = {'anchors': [[2.0, 1.0, 0.0], [-3.0, -2.0, 0.0], [-1.0, 3.0, 0.0]], 'mass': 1.0,
              'gravity': 9.81}
FIG2_ELLIPSE = {'center': [-1.0, 1.0, -2.0], 'semi_axes': [1.2, 1.2],
                'normal': [1.0, 2.0, -3.0]}
BASES = {'lab': {'robot': LAB_ROBOT, 'ellipse': LAB_ELLIPSE, 'omega': 2.6},
         'fig2': {'robot': FIG2_ROBOT, 'ellipse': FIG2_ELLIPSE, 'omega': 2.0}}
SEQUENCES = {'lab': [{'start': {}}, {'hold': {'periods': 1}}, {'change_frequency':
                     {'omega': 2.4}}, {'stop': {}}],
             'fig2': [{'start': {}}, {'hold': {'periods': 3}}, {'change_frequency':
                      {'omega': 2.5}}, {'rescale': {'factor': 1.2}}, {'move_center':
                      {'center': [-0.8, 1.1, -2.1]}}, {'stop': {}}]}
ABOVE = {'lab': [0.0, 0.0, 5.0], 'fig2': [-1.0, 1.0, 2.0]}  # centres above the anchors
# Auxiliary robot files a request may point at: name -> (content, needle of the error).
AUX_ROBOTS = {
    'robot_empty.yaml': (b'', 'robot_empty.yaml'),
    'robot_list.yaml': (b'- 1\n- 2\n', 'robot_list.yaml'),
    'robot_key_list.yaml': (b'robot: [1, 2, 3]\n', 'robot_key_list.yaml'),
    'robot_key_str.yaml': (b'robot: other.yaml\n', 'robot_key_str.yaml'),
    'robot_bad_mass.yaml': (b'/**:\n  ros__parameters:\n    anchors: [1.6, 0.0, 3.0, -0.8, '
                            b'1.4, 2.9, -0.8, -1.4, 3.1]\n    mass: -1.0\n', 'robot.mass'),
    'robot_ros_list.yaml': (b'/**:\n  ros__parameters: [1, 2]\n', 'robot_ros_list.yaml'),
    'robot_latin1.yaml': (b'mass: \xe9\xff\n', 'robot_latin1.yaml'),
    'robot_deep.yaml': (b'anchors: ' + b'[' * 3000 + b']' * 3000 + b'\n', 'robot_deep.yaml'),
    'robot_junk.yaml': (None, 'robot_junk.yaml'),  # random bytes, written per seed
}
# Files that are not a request mapping: text -> needle of the error ('' = the file path).
SYNTAX_JUNK = {'robot: [1, 2\n': '', 'a: b: c\n': '', '\tfoo: 1\n': '',
               'key: "unterminated\n': '', '%YAML 9.9\n---\na: 1\n': '',
               '--- !!python/object/apply:os.system [ls]\n': '', 'a: *undefined\n': '',
               '---\na: 1\n---\nb: 2\n': '', 'robot: !!binary ZZZ\n': '',
               '[' * 5000 + ']' * 5000 + '\n': '', '{' * 2000 + '}' * 2000 + '\n': '',
               '? [1, 2]\n: 3\n': '', '- !!set {a, b}\n': '', 'robot: &r [*r]\n': 'ellipse',
               '\ufeffrobot: {}\n': 'ellipse', 'ellipse: &e {center: *e}\n': 'robot'}


@dataclass
class Case:
    """One request file and what must come of it."""

    label: str
    command: str  # check | plan
    data: object = None  # YAML-dumped unless raw is given
    raw: Optional[bytes] = None
    expect: str = 'bad'  # bad | infeasible | not_feasible | any | same
    needles: Tuple[str, ...] = ()  # one must be in the error line ('' = the file path)
    reference: object = None  # expect 'same': this request must give the same verdict
    options: Tuple[str, ...] = ()
    kind: str = ''  # the input class the figures are counted by


def _dump(data: object) -> bytes:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None,
                          allow_unicode=True).encode('utf-8')


def _bad_vectors(rng: random.Random, n: int) -> list:
    good = [0.5] * n
    out = [[], good[:-1], good + [0.5], [good], 'abc', 1.0, {}, {'x': 1.0}, b'\x01', True,
           {1.0, 2.0}, None]
    for bad in (NAN, INF, -INF, 'a', None, True, [1.0], {}, HUGE_INT, -HUGE_INT, b'\x00'):
        vector = list(good)
        vector[rng.randrange(n)] = bad
        out.append(vector)
    return out


def _rand_structure(rng: random.Random, depth: int = 0) -> object:
    vocabulary = ['robot', 'ellipse', 'omega', 'anchors', 'mass', 'center', 'amplitude',
                  'phase', 'semi_axes', 'normal', 'sequence', 'start', 'x', '', 'ROBOT', 7]
    kind = rng.randrange(6 if depth < 4 else 3)
    if kind == 0:
        return rng.choice([NAN, INF, -0.0, 1e308, 5e-324, -1, 0, HUGE_INT, 2.6])
    if kind == 1:
        return rng.choice(['abc', '', True, None, b'\x00', 'robot', 'fig2_robot.yaml'])
    if kind == 2:
        return datetime.date(2000 + rng.randrange(50), 1, 1)
    if kind == 3:
        return [_rand_structure(rng, depth + 1) for _ in range(rng.randrange(5))]
    return {rng.choice(vocabulary): _rand_structure(rng, depth + 1)
            for _ in range(rng.randrange(1, 5))}


def _scalar_cases(base: str, command: str) -> list:
    """Return (path, value, expect, needles) for the scalar fields of a base request."""
    out = []
    extreme = 'not_feasible' if base == 'lab' else 'any'
    for key in ('mass', 'gravity'):
        for value in NONFINITE + JUNK + (HUGE_INT, -HUGE_INT, 0, -0.0, -1.0, -1e-300,
                                         -1e308, None):
            out.append((('robot', key), value, 'bad', (f'robot.{key}',)))
        for value in (1e308, 1e300, 5e-324, 1e-300, 10 ** 30):
            out.append((('robot', key), value, extreme, (f'robot.{key}',)))
    omega_bad = NONFINITE + JUNK + (HUGE_INT, 0, -0.0, -2.6, -1e308)
    for value in omega_bad:
        out.append((('omega',), value, 'bad', ('omega',)))
    for value in (1e308, 5e-324, 1e-300, 1e3):
        out.append((('omega',), value, 'not_feasible', ('omega',)))
    if base == 'lab':
        for value in NONFINITE + JUNK + (HUGE_INT, -1.0, -1e-300, -1e308, None):
            out.append((('robot', 'tension_min'), value, 'bad', ('robot.tension_min',)))
        for value in (1e308, 300.0):
            out.append((('robot', 'tension_min'), value, 'bad', ('robot.tension_max',)))
        for value in (0, -0.0):
            out.append((('robot', 'tension_min'), value, 'any', ('robot.tension',)))
        for key in ('tension_max', 'cable_speed_max'):
            for value in (NAN, -INF, -1.0, -1e-300, 'abc', [], {}, True, {1, 2}, [1.0]):
                out.append((('robot', key), value, 'bad', (f'robot.{key}',)))
            for value in (INF, 0, -0.0, None, 1e308, HUGE_INT, 5e-324):
                out.append((('robot', key), value, 'any', (f'robot.{key}', 'robot.tension')))
        out.append((('robot', 'tension_max'), 1.0, 'bad', ('robot.tension_max',)))
    return out


def _vector_cases(rng: random.Random, base: str) -> list:
    """Return (path, value, expect, needles) for the vector fields of a base request."""
    out = []
    ellipse = BASES[base]['ellipse']
    for key in ellipse:
        n = len(ellipse[key])
        for value in _bad_vectors(rng, n):
            out.append((('ellipse', key), value, 'bad', (f'ellipse.{key}',)))
        for index in range(n):
            for extreme in (1e308, -1e308, 1e20):
                value = list(ellipse[key])
                value[index] = extreme
                expect = 'any' if key in ('phase', 'normal') else 'not_feasible'
                # The Fig. 2 circle has no major axis: unequal semi-axes then need one.
                out.append((('ellipse', key), value, expect,
                            (f'ellipse.{key}', 'ellipse.major_axis')))
    out.append((('ellipse', 'center'), ABOVE[base], 'infeasible', ()))
    if base == 'lab':
        for value in ([-1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-0.0, 0.0, -0.0], [-1e-300, 1.0, 1.0]):
            out.append((('ellipse', 'amplitude'), value, 'bad', ('ellipse.amplitude',)))
        out.append((('ellipse', 'amplitude'), [5e-324, 0.0, 0.0], 'any', ('ellipse.',)))
    else:
        for value in ([0.0, 0.0], [-1.0, 1.0], [1.0, 2.0], [0.0, 0.5], [-0.0, -0.0]):
            out.append((('ellipse', 'semi_axes'), value, 'bad', ('ellipse.semi_axes',)))
        out.append((('ellipse', 'semi_axes'), [1.2, 5e-324], 'any', ('ellipse.',)))
        for value in ([0.0, 0.0, 0.0], [-0.0, 0.0, -0.0]):
            out.append((('ellipse', 'normal'), value, 'bad', ('ellipse.normal',)))
        out.append((('ellipse', 'normal'), [5e-324, 0.0, 0.0], 'any', ('ellipse.normal',)))
        for value in _bad_vectors(rng, 3) + [[2.0, 4.0, -6.0], [-1.0, -2.0, 3.0]]:
            if value is None:
                continue  # no major axis: allowed for a circle
            out.append((('ellipse', 'major_axis'), value, 'bad', ('ellipse.major_axis',)))
        out.append((('ellipse', 'rotation'), np.eye(3).tolist(), 'bad', ('ellipse.rotation',)))
    anchors_bad = [[[0, 0, 0], [1, 1, 1], [2, 2, 2]], [[1, 1, 3]] * 3,
                   [[0, 0, 0], [1, 0, 0], [0, 0, 1]], [[1, 2, 3], [4, 5, 6]], list(range(8)),
                   list(range(10)), [[1, 2], [3, 4], [5, 6]], 'abc', None, 1.0, {}, [[]],
                   [[1, 2, 3], [4, 5, 6], [7, 8, 'x']], [[1, 2, 3], [4, 5, 6], [7, 8, NAN]],
                   [[1, 2, 3], [4, 5, 6], [7, 8, True]], [[1, 2, 3], [4, 5, 6], [7, 8, [9]]],
                   [[1, 2, 3], [4, 5, 6], [7, 8, HUGE_INT]], [[INF, 0, 0], [0, 1, 0], [0, 0, 1]]]
    for value in anchors_bad:
        out.append((('robot', 'anchors'), value, 'bad', ('robot.anchors',)))
    scaled = (np.array(BASES[base]['robot']['anchors']) * 1e300).tolist()
    out.append((('robot', 'anchors'), scaled, 'any', ('robot.anchors',)))
    return out


def _set(data: dict, path: tuple, value: object) -> None:
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value


def _delete(data: dict, path: tuple) -> None:
    target = data
    for key in path[:-1]:
        target = target[key]
    del target[path[-1]]


def _request_cases(rng: random.Random, command: str, count: int) -> List[Case]:
    """Generate ``count`` malformed or hostile request files for one command."""
    pools = {}
    for base in BASES:
        pools[base] = _scalar_cases(base, command) + _vector_cases(rng, base)
    cases: List[Case] = []

    def new(base: str) -> dict:
        data = copy.deepcopy(BASES[base])
        if command == 'plan':
            data['sequence'] = copy.deepcopy(SEQUENCES[base])
        return data

    def field_case(base: str, path: tuple, value: object, expect: str,
                   needles: tuple) -> Case:
        data = new(base)
        _set(data, path, value)
        group = 'omega' if path == ('omega',) else 'robot.anchors' if path[-1] == 'anchors' \
            else 'robot numbers (mass, gravity, limits)' if path[0] == 'robot' \
            else 'ellipse vectors'
        how = {'bad': 'malformed', 'infeasible': 'infeasible'}.get(expect, 'extreme')
        return Case(f'{base} {".".join(map(str, path))} = {value!r:.60}', command, data,
                    expect=expect, needles=needles, kind=f'{group}: {how}')

    def op_field() -> Case:
        base = rng.choice(list(BASES))
        path, value, expect, needles = rng.choice(pools[base])
        return field_case(base, path, value, expect, needles)

    def op_element_minus_zero() -> Case:
        base = rng.choice(list(BASES))
        data = new(base)
        reference = new(base)
        key = rng.choice(list(data['ellipse']))
        data['ellipse'][key] = [-0.0 if x == 0.0 else x for x in data['ellipse'][key]]
        data['robot']['anchors'] = [[-0.0 if x == 0.0 else x for x in row]
                                    for row in data['robot']['anchors']]
        return Case(f'{base} -0.0 for every zero of ellipse.{key} and the anchors', command,
                    data, expect='same', reference=reference)

    def op_scaled_direction() -> Case:
        data, reference = new('fig2'), new('fig2')
        scale = rng.choice([1e300, 1e-300, 1e150, 1e-150])
        key = rng.choice(['normal', 'major_axis'])
        if key == 'major_axis':
            reference['ellipse']['semi_axes'] = data['ellipse']['semi_axes'] = [1.2, 0.8]
            reference['ellipse']['major_axis'] = [2.0, -1.0, 0.0]
            data['ellipse']['major_axis'] = [2.0 * scale, -1.0 * scale, 0.0]
        else:
            data['ellipse']['normal'] = [x * scale for x in data['ellipse']['normal']]
        return Case(f'fig2 ellipse.{key} scaled by {scale:g}', command, data, expect='same',
                    reference=reference)

    def op_flat_anchors() -> Case:
        base = rng.choice(list(BASES))
        data, reference = new(base), new(base)
        data['robot']['anchors'] = [x for row in data['robot']['anchors'] for x in row]
        return Case(f'{base} robot.anchors as 9 numbers', command, data, expect='same',
                    reference=reference)

    def op_delete() -> Case:
        base = rng.choice(list(BASES))
        data = new(base)
        choices = [(('robot',), 'bad', ('robot: missing',)),
                   (('ellipse',), 'bad', ('ellipse: missing',)),
                   (('robot', 'anchors'), 'bad', ('robot.anchors: missing',)),
                   (('ellipse', 'center'), 'bad', ('ellipse.center: missing',)),
                   (('robot', 'mass'), 'any', ('robot.',))]
        if command == 'check':
            choices.append((('omega',), 'any', ('omega',)))
        else:
            choices.append((('omega',), 'bad', ('omega',)))
            choices.append((('sequence',), 'bad', ('sequence',)))
        if base == 'lab':
            choices += [(('ellipse', 'phase'), 'bad', ('ellipse.phase: missing',)),
                        (('ellipse', 'amplitude'), 'bad', ('ellipse.amplitude: missing',)),
                        (('robot', 'tension_max'), 'any', ('robot.',))]
        else:
            choices += [(('ellipse', 'semi_axes'), 'bad', ('ellipse',)),
                        (('ellipse', 'normal'), 'bad', ('ellipse.normal',))]
        path, expect, needles = rng.choice(choices)
        _delete(data, path)
        return Case(f'{base} without {".".join(path)}', command, data, expect=expect,
                    needles=needles)

    def op_unknown_key() -> Case:
        base = rng.choice(list(BASES))
        data = new(base)
        where = rng.choice(['', 'robot', 'ellipse'])
        key = rng.choice(['speed', 'Robot', 'omega ', 'x' * 200, 'ünïcode', '1e3', 'null'])
        mixed = rng.random() < 0.3
        target = data if not where else data[where]
        if base == 'lab' and where == 'ellipse' and rng.random() < 0.3:
            target['semi_axes'] = [1.0, 0.5]  # both forms at once
            return Case(f'{base} both ellipse forms', command, data,
                        needles=('ellipse.semi_axes',))
        target[key] = 1.0
        if mixed:
            target[17] = 'an integer key'  # unknown keys of mixed types
        prefix = f'{where}.' if where else ''
        return Case(f'{base} unknown key {prefix}{key!r:.20}{" + 17" if mixed else ""}',
                    command, data, needles=('unknown key',))

    def op_replace_mapping() -> Case:
        base = rng.choice(list(BASES))
        data = new(base)
        key = rng.choice(['robot', 'ellipse'])
        value = rng.choice([42, [1, 2], None, True, 'abc', '', 2.5, {}, [[]], b'\x00',
                            {17: 1.0, 'radius': 2.0}])
        data[key] = value
        needles = (key,)
        if key == 'robot' and isinstance(value, str):
            needles = ('is a directory',) if value == '' else (value,)
        if key == 'robot' and isinstance(value, dict):
            needles = ('robot.',)
        if key == 'ellipse' and value == {}:
            needles = ('ellipse',)
        return Case(f'{base} {key} = {value!r}', command, data, needles=needles)

    def op_robot_file() -> Case:
        base = rng.choice(list(BASES))
        data = new(base)
        name = rng.choice(list(AUX_ROBOTS) + ['robot_dir', 'missing_robot.yaml'])
        data['robot'] = name
        needle = {'robot_dir': 'is a directory', 'missing_robot.yaml': 'missing_robot.yaml'} \
            .get(name) or AUX_ROBOTS[name][1]
        return Case(f'{base} robot file {name}', command, data, needles=(needle,))

    def op_top_level() -> Case:
        value = rng.choice([[1, 2], 42, 'text', None, True, 2.5, [BASES['lab']]])
        raw = b'' if value is None and rng.random() < 0.5 else None
        return Case(f'top level {value!r:.30}', command, value, raw=raw,
                    needles=('top level',))

    def op_syntax() -> Case:
        text = rng.choice(list(SYNTAX_JUNK))
        return Case(f'YAML {text[:24]!r}', command, raw=text.encode(),
                    needles=(SYNTAX_JUNK[text],))

    def op_random_bytes() -> Case:
        size = rng.choice([1, 7, 64, 512, 4096])
        raw = rng.randbytes(size)
        if rng.random() < 0.3:
            raw = bytes(rng.choice(b'abc:{}[]- \n\t#&*!|>%@`"\'') for _ in range(size))
        return Case(f'{size} random bytes', command, raw=raw, needles=())

    def op_random_structure() -> Case:
        data = {rng.choice(['robot', 'ellipse', 'omega', 'sequence', 'x']):
                _rand_structure(rng) for _ in range(rng.randrange(1, 5))}
        return Case(f'random structure {str(data)[:40]}', command, data, needles=())

    def op_centre_above() -> Case:
        base = rng.choice(list(BASES))
        data = new(base)
        data['ellipse']['center'] = list(ABOVE[base])
        if command == 'plan':
            return Case(f'{base} centre above the anchors', command, data, expect='infeasible')
        return Case(f'{base} centre above the anchors', command, data, expect='infeasible')

    operators: List[Tuple[Callable[[], Case], int]] = [
        (op_field, 40), (op_element_minus_zero, 3), (op_scaled_direction, 3),
        (op_flat_anchors, 1), (op_delete, 8), (op_unknown_key, 6), (op_replace_mapping, 6),
        (op_robot_file, 6), (op_top_level, 3), (op_syntax, 4), (op_random_bytes, 5),
        (op_random_structure, 5), (op_centre_above, 1)]
    if command == 'plan':
        operators += [(lambda: _plan_step_case(rng, new), 45)]
    ops, weights = zip(*operators)
    classes = {op_element_minus_zero: 'equivalent forms (-0.0, scaled directions, 9 anchors)',
               op_scaled_direction: 'equivalent forms (-0.0, scaled directions, 9 anchors)',
               op_flat_anchors: 'equivalent forms (-0.0, scaled directions, 9 anchors)',
               op_delete: 'missing keys', op_unknown_key: 'unknown keys (any type)',
               op_replace_mapping: 'robot / ellipse not a mapping',
               op_robot_file: 'robot files: missing, directory, junk, wrong shape, deep',
               op_top_level: 'top level not a mapping', op_syntax: 'YAML syntax and aliases',
               op_random_bytes: 'random bytes as the file',
               op_random_structure: 'random YAML structures',
               op_centre_above: 'centre above the anchors (well-formed, infeasible)'}
    for case in _corpus(command, new):
        case.kind = 'regression corpus (inputs that once crashed or fooled)'
        cases.append(case)
    while len(cases) < count:
        op = rng.choices(ops, weights)[0]
        case = op()
        case.kind = case.kind or classes.get(op, '')
        cases.append(case)
    return cases


def _corpus(command: str, new: Callable[[str], dict]) -> List[Case]:
    """Return the inputs that once crashed or fooled a command: tried whatever the seed."""
    def case(label: str, base: str, edits: dict, expect: str = 'bad', needles: tuple = (),
             reference: Optional[dict] = None) -> Case:
        data = new(base)
        for path, value in edits.items():
            _set(data, path, value)
        return Case(f'corpus: {label}', command, data, expect=expect, needles=needles,
                    reference=reference)

    def scaled(key: str, scale: float) -> Tuple[dict, dict]:
        reference = new('fig2')
        reference['ellipse'].update(semi_axes=[1.2, 0.8], major_axis=[2.0, -1.0, 0.0])
        data = copy.deepcopy(reference)
        data['ellipse'][key] = [x * scale for x in data['ellipse'][key]]
        return data, reference

    normal, normal_ref = scaled('normal', 1e300)
    axis, axis_ref = scaled('major_axis', 1e-300)
    cases = [
        case('a 400-digit omega', 'lab', {('omega',): HUGE_INT}, needles=('omega',)),
        case('a 400-digit centre', 'lab', {('ellipse', 'center'): [HUGE_INT, 0, 1.5]},
             needles=('ellipse.center',)),
        case('true as an amplitude', 'lab', {('ellipse', 'amplitude'): [True, 0.9, 0.25]},
             needles=('ellipse.amplitude',)),
        case('amplitude 1e20 m', 'lab', {('ellipse', 'amplitude'): [1e20, 0.9, 0.25]},
             'not_feasible', ('ellipse.amplitude',)),
        case('centre 1e308 m down', 'lab', {('ellipse', 'center'): [0.0, 0.0, -1e308]},
             'not_feasible', ('ellipse.center',)),
        case('mass 1e308 kg', 'lab', {('robot', 'mass'): 1e308}, 'not_feasible',
             ('robot.mass',)),
        case('a 400-digit tension_max', 'lab', {('robot', 'tension_max'): HUGE_INT}, 'any',
             ('robot.tension_max',)),
        case('anchors x 1e300', 'fig2', {('robot', 'anchors'): (np.array(
            FIG2_ROBOT['anchors']) * 1e300).tolist()}, 'any', ('robot.anchors',)),
        case('unknown keys of mixed types', 'lab', {('speed',): 1, (17,): 2},
             needles=('unknown key',)),
        case('robot file whose robot is a list', 'lab', {('robot',): 'robot_key_list.yaml'},
             needles=('robot_key_list.yaml',)),
        case('robot file nested 3000 deep', 'fig2', {('robot',): 'robot_deep.yaml'},
             needles=('robot_deep.yaml',)),
        Case('corpus: normal x 1e300', command, normal, expect='same', reference=normal_ref),
        Case('corpus: major axis x 1e-300', command, axis, expect='same', reference=axis_ref),
        Case('corpus: 5000 nested lists', command, raw=b'[' * 5000 + b']' * 5000,
             needles=('',))]
    if command == 'plan':
        cases += [
            case('a change_frequency of 5e-324 s', 'fig2', {('sequence', 2): {
                'change_frequency': {'omega': 2.2, 'duration': 5e-324}}}, 'not_feasible',
                ('sequence[3]',)),
            case('a stop of 1e200 s', 'lab', {('sequence', 3): {'stop': {'duration': 1e200}}},
                 'any', ('sequence[4]',)),
            case('a hold of 1e308 periods', 'fig2', {('sequence', 1): {'hold': {
                'periods': 1e308}}}, 'any', ('sequence[2]',)),
            case('move_center to 1e20 m', 'fig2', {('sequence', 4): {'move_center': {
                'center': [1e20, 1.0, -2.0]}}}, 'not_feasible', ('sequence[5]',)),
            case('a 400-digit tension_margin', 'lab', {('tension_margin',): HUGE_INT},
                 needles=('tension_margin',))]
    return cases


PLAN_CLASSES = ('plan: sequence not a list of steps', 'plan: step not a one-key mapping',
                'plan: unknown step', 'plan: step parameters not a mapping',
                'plan: unknown step parameter', 'plan: step number malformed',
                'plan: move_center centre malformed', 'plan: required step parameter missing',
                'plan: step value well-formed but extreme', 'plan: steps in an impossible order',
                'plan: start duration extreme', 'plan: duration_mode / tension_margin malformed')


def _plan_step_case(rng: random.Random, new: Callable[[str], dict]) -> Case:
    """Return a plan request with one malformed or hostile step or plan option."""
    choice = rng.randrange(len(PLAN_CLASSES))
    case = _plan_step_choice(rng, new, choice)
    case.kind = PLAN_CLASSES[choice]
    return case


def _plan_step_choice(rng: random.Random, new: Callable[[str], dict], choice: int) -> Case:
    base = rng.choice(list(BASES))
    data = new(base)
    steps = data['sequence']
    k = rng.randrange(1, len(steps))  # keep the start (or replace it below)
    where = f'sequence[{k + 1}]'
    if choice == 0:
        value = rng.choice([None, {}, 'start', 1, [], {'start': {}}, [[]]])
        data['sequence'] = value
        return Case(f'{base} sequence = {value!r}', 'plan', data, needles=('sequence',))
    if choice == 1:
        value = rng.choice(['start', 1, [], None, {'start': {}, 'stop': {}}, {}, 2.5, True])
        steps[k] = value
        return Case(f'{base} {where} = {value!r}', 'plan', data, needles=(where,))
    if choice == 2:
        kind = rng.choice(['jump', 'Start', '', 'stop ', 'periodic', 'hold_on', None, 7])
        steps[k] = {kind: {}}
        return Case(f'{base} {where} unknown step {kind!r}', 'plan', data, needles=(where,))
    if choice == 3:
        kind = rng.choice(['start', 'stop', 'change_frequency', 'hold'])
        value = rng.choice([[1], 'fast', 3, True, [{}]])
        steps[k] = {kind: value}
        return Case(f'{base} {where}.{kind} = {value!r}', 'plan', data,
                    needles=(f'{where}.{kind}',))
    if choice == 4:
        steps[k] = {'change_frequency': {'omega': 2.4, 'speed': 1.0}}
        return Case(f'{base} {where} unknown parameter', 'plan', data,
                    needles=(f'{where}.change_frequency.speed',))
    if choice == 5:
        kind, key = rng.choice([('change_frequency', 'omega'), ('rescale', 'factor'),
                                ('hold', 'periods'), ('hold', 'duration'), ('stop', 'duration'),
                                ('change_frequency', 'duration'), ('move_center', 'omega')])
        value = rng.choice(NONFINITE + JUNK + (HUGE_INT, 0, -0.0, -1.0, None, -1e308))
        params = {'change_frequency': {'omega': 2.4}, 'rescale': {'factor': 1.1},
                  'hold': {}, 'stop': {}, 'move_center': {'center': data['ellipse']['center']}
                  }[kind]
        params = dict(params)
        params[key] = value
        steps[k] = {kind: params}
        return Case(f'{base} {where}.{kind}.{key} = {value!r:.40}', 'plan', data,
                    needles=(f'{where}.{kind}.{key}',))
    if choice == 6:
        value = rng.choice(_bad_vectors(rng, 3))
        steps[k] = {'move_center': {'center': value}}
        return Case(f'{base} {where}.move_center.center = {value!r:.40}', 'plan', data,
                    needles=(f'{where}.move_center.center',))
    if choice == 7:
        kind = rng.choice(['change_frequency', 'rescale', 'move_center', 'hold', 'hold2'])
        params = {'hold2': {'periods': 1, 'duration': 1.0}}.get(kind, {})
        steps[k] = {kind.rstrip('2'): params}
        needle = {'change_frequency': f'{where}.change_frequency.omega',
                  'rescale': f'{where}.rescale.factor',
                  'move_center': f'{where}.move_center.center'}.get(kind, f'{where}')
        return Case(f'{base} {where} {kind} without its parameter', 'plan', data,
                    needles=(needle,))
    if choice == 8:
        extreme = rng.choice([
            ({'rescale': {'factor': 1e308}}, 'not_feasible'),
            ({'rescale': {'factor': 1e6}}, 'not_feasible'),
            ({'rescale': {'factor': 1e-308}}, 'any'),
            ({'change_frequency': {'omega': 1e308}}, 'not_feasible'),
            ({'change_frequency': {'omega': 1e-308}}, 'not_feasible'),
            ({'change_frequency': {'omega': 2.2, 'duration': 1e-308}}, 'not_feasible'),
            ({'change_frequency': {'omega': 2.2, 'duration': 5e-324}}, 'not_feasible'),
            ({'change_frequency': {'omega': 2.4, 'duration': 1e308}}, 'any'),
            ({'stop': {'duration': 1e308}}, 'any'),
            ({'stop': {'duration': 1e200}}, 'any'),
            ({'rescale': {'factor': 1.1, 'duration': 1e300}}, 'any'),
            ({'move_center': {'center': [1e20, 0.0, -2.0]}}, 'not_feasible'),
            ({'move_center': {'center': [0.0, 0.0, 1e308]}}, 'not_feasible'),
            ({'move_center': {'center': [0.0, -1e10, 1.5]}}, 'not_feasible'),
            ({'move_center': {'center': ABOVE[base]}}, 'not_feasible'),
            ({'move_center': {'center': data['ellipse']['center'], 'omega': 1e308}},
             'not_feasible'),
            ({'hold': {'periods': 1e308}}, 'any'),
            ({'hold': {'duration': 1e308}}, 'any'),
            ({'hold': {'duration': 5e-324}}, 'any')])
        steps[k] = extreme[0]
        return Case(f'{base} {where} = {extreme[0]}', 'plan', data, expect=extreme[1],
                    needles=(where,))
    if choice == 9:
        order = rng.choice([[{'stop': {}}], [{'start': {}}, {'start': {}}],
                            [{'change_frequency': {'omega': 2.4}}], [{'hold': {'periods': 1}}],
                            [{'start': {}}, {'stop': {}}, {'rescale': {'factor': 1.1}}]])
        data['sequence'] = order
        # malformed as a sequence: bad input, found before anything is planned
        return Case(f'{base} sequence {order}', 'plan', data, expect='bad',
                    needles=('sequence[',))
    if choice == 10:
        steps[0] = {'start': {'duration': rng.choice([1e308, 1e200, 1e-300, 5e-324])}}
        duration = steps[0]['start']['duration']
        return Case(f'{base} start duration {duration:g}', 'plan', data,
                    expect='any' if duration > 1 else 'not_feasible',
                    needles=('sequence[1]', 'duration'))
    key, value = rng.choice([('duration_mode', v) for v in ('fast', 1, None, [], 'EXACT', '')]
                            + [('tension_margin', v) for v in (NAN, -1.0, 2e9, 'x', [], True,
                                                               HUGE_INT, INF, None)])
    data[key] = value
    return Case(f'{base} {key} = {value!r}', 'plan', data, needles=(key,))


@dataclass
class Outcome:
    """What one in-process run of cli.main gave."""

    rc: object
    out: str
    err: str
    warnings: list
    crash: str = ''


def run_cli(argv: List[str]) -> Outcome:
    out, err = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = cli.main(argv)
            except KeyboardInterrupt:
                raise
            except BaseException:  # noqa: B902 - SystemExit included: nothing may escape
                return Outcome(None, out.getvalue(), err.getvalue(), _shown(caught),
                               traceback.format_exc())
    return Outcome(rc, out.getvalue(), err.getvalue(), _shown(caught))


def _shown(caught: list) -> list:
    """
    Return the warnings a user would see, as text.

    Not the deprecations of third-party imports, nor ResourceWarnings: Python hides those by
    default, and in this process they come from the collector finalising other tests' objects.
    """
    hidden = (DeprecationWarning, PendingDeprecationWarning, ResourceWarning)
    return [f'{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})'
            for w in caught if not issubclass(w.category, hidden)]


def _error_line_problem(command: str, err: str, needles: tuple, path: str) -> str:
    """Return what is wrong with the stderr of an exit-2 run ('' if nothing)."""
    lines = [line for line in err.splitlines() if line.strip()]
    if len(lines) != 1:
        return f'{len(lines)} stderr lines: {err[:300]!r}'
    line = lines[0]
    if 'Traceback' in line or not line.startswith(f'cspr-traj {command}: error: '):
        return f'not a one-line error: {line[:200]!r}'
    message = line[len(f'cspr-traj {command}: error: '):]
    if not re.match(r'^\S[^:]*: \S', message):
        return f'the message names no field or file: {line[:200]!r}'
    wanted = [path if n == '' else n for n in needles]
    if wanted and not any(n in line for n in wanted):
        return f'the message does not name {" or ".join(wanted)}: {line[:200]!r}'
    return ''


def _verdict(outcome: Outcome) -> Optional[dict]:
    try:
        return json.loads(outcome.out)
    except ValueError:
        return None


def _judge(case: Case, outcome: Outcome, path: str, reference: Optional[Outcome]) -> str:
    """Return why the outcome is wrong for the case ('' if it is as expected)."""
    rc = outcome.rc
    if rc not in (0, 1, 2):
        return f'exit status {rc!r}'
    if rc == 2:
        if case.expect in ('infeasible', 'same') and not (
                case.expect == 'same' and reference is not None and reference.rc == 2):
            return f'exit 2 where exit {1 if case.expect == "infeasible" else reference.rc} ' \
                f'was expected: {last_line(outcome.err)[:200]}'
        problem = _error_line_problem(case.command, outcome.err, case.needles, path)
        if problem:
            return problem
        if outcome.out.strip():
            return f'exit 2 with output on stdout: {outcome.out[:100]!r}'
        if outcome.warnings:
            return f'{len(outcome.warnings)} warnings before the error (extra stderr ' \
                f'lines): {outcome.warnings[:2]}'
        return ''
    if case.expect == 'bad':
        return f'malformed input accepted with exit {rc}: {outcome.out.strip()[:200]!r}'
    if outcome.err.strip():
        return f'exit {rc} with stderr {outcome.err[:200]!r}'
    verdict = _verdict(outcome)
    if '--json' in case.options:
        if verdict is None:
            return f'exit {rc} without a JSON report: {outcome.out[:100]!r}'
        if bool(verdict.get('feasible')) != (rc == 0):
            return f'exit {rc} but feasible is {verdict.get("feasible")!r}'
        duration = verdict.get('duration')
        if case.command == 'plan' and rc == 0 and not (
                isinstance(duration, (int, float)) and math.isfinite(duration)):
            return f'plan accepted with a duration of {duration} s'
    elif rc == 1 and 'INFEASIBLE' not in outcome.out:
        return f'exit 1 without INFEASIBLE: {outcome.out[:100]!r}'
    if case.expect in ('infeasible', 'not_feasible') and rc == 0:
        return f'reported feasible: {outcome.out.strip().splitlines()[0][:200]!r}'
    if case.expect == 'same':
        if rc != reference.rc:
            return f'exit {rc}, the equivalent request gives {reference.rc}'
        mine, theirs = verdict, _verdict(reference)
        if mine is not None and theirs is not None and case.command == 'check':
            for key in ('omega_min', 'omega_max', 'omega_n'):
                a, b = mine.get(key), theirs.get(key)
                same = (a is None) == (b is None) and (
                    a is None or math.isclose(a, b, rel_tol=1e-6))
                if not same:
                    return f'{key} {a} differs from the equivalent request: {b}'
    return ''


def _write_aux(directory: Path, rng: random.Random) -> None:
    for name, (content, _) in AUX_ROBOTS.items():
        (directory / name).write_bytes(rng.randbytes(300) if content is None else content)
    (directory / 'robot_dir').mkdir()


def _case_file(directory: Path, index: int, case: Case) -> Path:
    path = directory / f'case_{index:04d}.yaml'
    path.write_bytes(case.raw if case.raw is not None else _dump(case.data))
    return path


def cli_fuzz(tmp_path: Path, command: str, count: int, name: str) -> List[tuple]:
    rng = random.Random(f'{SEED}-{command}')
    directory = tmp_path / command
    directory.mkdir()
    _write_aux(directory, rng)
    for base in BASES:  # the unmutated requests must be accepted, else nothing is tested
        data = copy.deepcopy(BASES[base])
        if command == 'plan':
            data['sequence'] = SEQUENCES[base]
        path = directory / f'base_{base}.yaml'
        path.write_bytes(_dump(data))
        outcome = run_cli([command, str(path), '--json'])
        assert outcome.rc == 0, (base, outcome)
    t = tally(name)
    results = []
    for index, case in enumerate(_request_cases(rng, command, count)):
        if rng.random() < 0.5:
            case.options += ('--json',)
        if command == 'plan' and rng.random() < 0.2 and not (
                isinstance(case.data, dict) and 'duration_mode' in case.data):
            case.options += ('--duration-mode', rng.choice(['exact', 'bound']))
        path = _case_file(directory, index, case)
        argv = [command, str(path), *case.options]
        reference = None
        if case.expect == 'same':
            ref_path = _case_file(directory, index + 100000, Case('', command, case.reference))
            reference = run_cli([command, str(ref_path), *case.options])
        outcome = run_cli(argv)
        t.tried += 1
        label = f'{command} #{index} {case.label}'
        if outcome.crash:
            t.bad(label, 'crash: ' + last_line(outcome.crash), crash=True, cls=case.kind)
        else:
            problem = _judge(case, outcome, str(path), reference)
            if problem:
                t.bad(label, problem, cls=case.kind)
            else:
                t.ok(rejected=outcome.rc != 0, cls=case.kind)
        results.append((argv, outcome, case))
    noisy = sum(1 for _, o, _ in results if o.warnings and o.rc in (0, 1))
    print(f'\n{command}: {noisy} of {len(results)} runs emitted Python warnings (numpy '
          'overflow on well-formed extremes, exit 0 or 1; an exit-2 run with one fails)')
    return results


def run_processes(commands: List[List[str]], parallel: int = 3) -> List[tuple]:
    """Run commands as real processes, a few at a time: (returncode, stdout, stderr)."""
    results: List[Optional[tuple]] = [None] * len(commands)
    running: List[tuple] = []
    pending = list(enumerate(commands))
    while pending or running:
        while pending and len(running) < parallel:
            index, argv = pending.pop(0)
            proc = subprocess.Popen(cli_command(*argv), env=child_env(), cwd=str(ROOT),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            running.append((index, proc))
        index, proc = running.pop(0)
        out, err = proc.communicate(timeout=120)
        results[index] = (proc.returncode, out, err)
    return results


# ------------------------------------------------------------------ generator node

GEN_PARAMS = [('anchors', [1.6, 0.0, 3.0, -0.8, 1.4, 2.9, -0.8, -1.4, 3.1]), ('mass', 2.0),
              ('tension_min', 2.0), ('tension_max', 200.0), ('cable_speed_max', 4.0),
              ('rest_position', [0.0, 0.0, 1.5]), ('stream_mode', 'manual'),
              ('require_state', False)]
REQUEST_SIZES = {'center': 3, 'amplitude': 3, 'phase': 3, 'semi_axes': 2, 'normal': 3,
                 'major_axis': 3}
SCALARS = ('omega', 'factor', 'duration')


class GeneratorRig:
    """A generator node, a client node and one executor in a private context."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.logging import LoggingSeverity
        from rclpy.parameter import Parameter
        from rcl_interfaces.srv import SetParameters
        from cspr_dynamic_traj.client import GeneratorClient
        from cspr_dynamic_traj.ros.trajectory_generator import TrajectoryGenerator
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=new_domain_id())
        self.gen = TrajectoryGenerator(context=self.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in GEN_PARAMS])
        self.gen.get_logger().set_level(LoggingSeverity.ERROR)  # hundreds of rejections
        self.node = rclpy.create_node('fuzz_client', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.gen)
        self.executor.add_node(self.node)
        self.client = GeneratorClient(self.node, executor=self.executor)
        self.set_parameters = self.node.create_client(
            SetParameters, '/cspr/trajectory_generator/set_parameters')
        assert self.client.wait(10.0) and self.client._wait_for(self.set_parameters, 10.0)

    def close(self) -> None:
        import rclpy
        self.executor.shutdown()
        self.gen.destroy_node()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def advance(self, t: float) -> None:
        """Stream up to plan time t (manual mode: the stream's own time rules)."""
        index = int(round(t * self.gen.rate))
        if index > self.gen.last_index:
            self.gen.publish_at(index)

    def raw_set(self, params: list, atomic: bool = False) -> List[tuple]:
        """Set raw rcl_interfaces Parameter messages through a parameter service."""
        from rcl_interfaces.srv import SetParameters, SetParametersAtomically
        if atomic:
            result = self.client._call(self.client.param_client,
                                       SetParametersAtomically.Request(parameters=params), 10.0)
            return [(result.result.successful, result.result.reason)]
        result = self.client._call(self.set_parameters,
                                   SetParameters.Request(parameters=params), 10.0)
        return [(r.successful, r.reason) for r in result.results]

    def request_values(self) -> dict:
        return {k: _plain_value(p.value)
                for k, p in self.gen.get_parameters_by_prefix('request').items()}


def _plain_value(value: object) -> object:
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        return repr(list(value))
    return repr(value)


def raw_param(name: str, kind: str, value: object):
    """Return an rcl_interfaces/Parameter of any type, built field by field."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    types = {'not_set': ParameterType.PARAMETER_NOT_SET, 'bool': ParameterType.PARAMETER_BOOL,
             'integer': ParameterType.PARAMETER_INTEGER,
             'double': ParameterType.PARAMETER_DOUBLE, 'string': ParameterType.PARAMETER_STRING,
             'byte_array': ParameterType.PARAMETER_BYTE_ARRAY,
             'bool_array': ParameterType.PARAMETER_BOOL_ARRAY,
             'integer_array': ParameterType.PARAMETER_INTEGER_ARRAY,
             'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
             'string_array': ParameterType.PARAMETER_STRING_ARRAY}
    msg = ParameterValue(type=types[kind])
    if kind != 'not_set':
        setattr(msg, f'{kind}_value', value)
    return Parameter(name=name, value=msg)


class Motion:
    """The plan and its setpoints on a fixed future time grid, to compare after a request."""

    def __init__(self, gen, t0: float) -> None:
        self.grid = np.linspace(t0, t0 + 40.0, 801)
        self.plan = gen.core.plan
        self.segments = list(gen.core.plan.segments)
        self.values = self._values(gen)

    def _values(self, gen) -> tuple:
        s = gen.core.sample(self.grid)
        return tuple(np.array(x, copy=True) for x in (s.p, s.v, s.a, s.rho, s.rho_dot, s.tau))

    def change(self, gen) -> str:
        """Return how the motion changed ('' if it did not)."""
        if gen.core.plan is not self.plan:
            return 'the plan object was replaced'
        now = gen.core.plan.segments
        if len(now) != len(self.segments) or any(a is not b for a, b in zip(now, self.segments)):
            return f'segments changed: {[s.kind for s in self.segments]} -> ' \
                f'{[s.kind for s in now]}'
        for before, after in zip(self.values, self._values(gen)):
            if not np.array_equal(before, after, equal_nan=True):
                return f'setpoints changed by up to {np.nanmax(np.abs(after - before)):.3g}'
        return ''


def _hostile_parameter(rng: random.Random) -> Tuple[str, str, object, str]:
    """Return (key, raw type, value, how it is sent) that the parameter callback refuses."""
    key = rng.choice(list(REQUEST_SIZES) + list(SCALARS))
    if key in REQUEST_SIZES:
        n = REQUEST_SIZES[key]
        good = [0.5] * n
        choice = rng.randrange(9)
        if choice == 0:
            return key, 'double_array', [0.5] * rng.choice([1, n - 1, n + 1, 7]), 'any'
        if choice == 1:
            value = list(good)
            value[rng.randrange(n)] = rng.choice(NONFINITE)
            return key, 'double_array', value, 'any'
        if choice == 2:
            return key, 'bool_array', [True] * n, 'any'
        if choice == 3:
            return key, 'string_array', ['0.5'] * n, 'any'
        if choice == 4:
            return key, 'byte_array', [b'\x01'] * n, 'raw'
        if choice == 5:
            return key, 'double', 0.5, 'any'
        if choice == 6:
            return key, 'string', rng.choice(['[0.5, 0.5, 0.5]', '', 'nan']), 'any'
        if choice == 7:
            return key, 'bool', True, 'any'
        return key, 'integer', 3, 'any'
    choice = rng.randrange(7)
    if choice == 0:
        return key, 'double', rng.choice(NONFINITE), 'any'
    if choice == 1:
        return key, 'string', rng.choice(['2.6', 'fast', '']), 'any'
    if choice == 2:
        return key, 'bool', rng.choice([True, False]), 'any'
    if choice == 3:
        return key, 'double_array', [2.6], 'any'
    if choice == 4:
        return key, 'integer_array', [1, 2], 'any'
    if choice == 5:
        return key, 'byte_array', [b'\x02'], 'raw'
    return key, 'string_array', ['2.6'], 'any'


def _python_value(kind: str, value: object) -> object:
    if kind == 'integer_array':
        return [int(x) for x in value]
    return value


LAB_REQUEST = {'center': [0.0, 0.0, 1.5], 'amplitude': [1.1, 0.9, 0.25],
               'phase': [0.0, 1.5707963267948966, 0.6]}


def infeasible_request(rng: random.Random, kind: str, phase: str, center: list,
                       omega: float) -> tuple:
    """Return (values, needles) of a well-formed request the trigger must reject."""
    ellipse = dict(LAB_REQUEST, center=list(center))
    other = omega + 0.25 if omega > 0.0 else 2.4  # a real change (the same omega is a no-op)
    choices = {
        'check': [
            (dict(ellipse, amplitude=[-1.0, 0.0, 0.0], omega=2.6), ('request.amplitude',)),
            (dict(ellipse, amplitude=[0.0, 0.0, 0.0], omega=2.6), ('request.amplitude',)),
            ({'center': center, 'semi_axes': [1.0, 0.5], 'omega': 2.6}, ('request.normal',)),
            ({'center': center, 'semi_axes': [0.5, 1.0], 'normal': [0, 0, 1]},
             ('request.semi_axes',)),
            ({'center': center, 'semi_axes': [1.0, 0.5], 'normal': [0.0, 0.0, 0.0]},
             ('request.normal',)),
            ({'center': center, 'semi_axes': [1.0, 0.5], 'normal': [0.0, 0.0, 1.0],
              'major_axis': [0.0, 0.0, 2.0]}, ('request.major_axis',)),
            (dict(ellipse, center=[0.0, 0.0, 5.0], omega=2.6), ('infeasible',)),
            (dict(ellipse, omega=1e308), ('outside the admissible range',
                                          'above the physical bound')),
            (dict(ellipse, omega=-2.6), ('request.omega',)),
            (dict(ellipse, factor=-1.0, omega=2.6), ('request.factor',)),
            (dict(ellipse, duration=-1.0, omega=2.6), ('request.duration',)),
            (dict(ellipse, center=[1e20, 0.0, 1.5], omega=2.6), ('infeasible', 'request.')),
            (dict(ellipse, amplitude=[1e300, 0.9, 0.25], omega=2.6), ('infeasible', 'request.')),
            ({'omega': 2.6}, ('no ellipse',))],
        'start': [
            (dict(ellipse), ('request.omega',)),
            (dict(ellipse, omega=1e308), ('outside the admissible range',
                                          'above the physical bound')),
            (dict(ellipse, omega=5e-324), ('outside the admissible range',)),
            (dict(ellipse, amplitude=[-1.0, 0.0, 0.0], omega=2.6), ('request.amplitude',)),
            (dict(ellipse, center=[5.0, 0.0, 1.5], omega=2.6), ('static workspace',)),
            (dict(ellipse, center=[0.0, 0.0, 5.0], omega=2.6), ('static workspace',)),
            (dict(ellipse, center=[1e20, 0.0, 1.5], omega=2.6),
             ('static workspace', 'request.center')),
            (dict(ellipse, amplitude=[1e20, 0.9, 0.25], omega=2.6), ('infeasible', 'request.')),
            (dict(ellipse, omega=2.6, duration=1e-300), ('unsafe', 'duration')),
            (dict(ellipse, omega=2.6, duration=1e308), ('duration',)),
            (dict(ellipse, omega=2.6, duration=1e200), ('duration',)),
            ({'omega': 2.6}, ('no ellipse',)),
            (dict(ellipse, omega=2.6, factor=-2.0), ('request.factor',))],
        'change_frequency': [
            ({'omega': 1e308}, ('outside the admissible range', 'above the physical bound')),
            ({'omega': 5e-324}, ('outside the admissible range',)),
            ({'omega': 10.0}, ('outside the admissible range',)),
            ({}, ('request.omega',)),
            ({'omega': -2.4}, ('request.omega',)),
            ({'omega': other, 'duration': 1e-300}, ('unsafe', 'duration')),
            ({'omega': other, 'duration': 1e308}, ('duration',)),
            ({'omega': other, 'duration': 1e200}, ('duration',))],
        'rescale': [
            ({'factor': 1e308}, ('infeasible',)),
            ({'factor': 100.0}, ('infeasible',)),
            ({}, ('request.factor',)),
            ({'factor': -1.0}, ('request.factor',)),
            ({'factor': 1.1, 'duration': 1e-300}, ('unsafe', 'duration')),
            ({'factor': 1.1, 'duration': 1e300}, ('duration',))],
        'move_center': [
            ({}, ('request.center',)),
            ({'center': [1e20, 0.0, 1.5]}, ('infeasible', 'request.center')),
            ({'center': [0.0, 0.0, 5.0]}, ('infeasible', 'above')),
            ({'center': [5.0, 0.0, 1.5]}, ('infeasible', 'outside')),
            ({'center': [0.0, 0.0, 1e308]}, ('infeasible', 'request.center')),
            ({'center': [0.05, 0.0, 1.5], 'omega': 1e308},
             ('outside the admissible range', 'above the physical bound')),
            ({'center': [0.05, 0.0, 1.5], 'duration': 1e-300}, ('unsafe', 'duration')),
            ({'center': [0.05, 0.0, 1.5], 'duration': 1e300}, ('duration',))],
        'stop': [
            ({'duration': 1e-300}, ('unsafe', 'duration')),
            ({'duration': 5e-324}, ('unsafe', 'duration')),
            ({'duration': 1e308}, ('duration',)),
            ({'duration': 1e200}, ('duration',))]}
    # Where the plan ends moving (a stop that runs ends at rest: a start may follow it).
    moving = phase in ('RAMP', 'PENDING', 'PERIODIC', 'TRANSITION')
    if kind == 'start' and moving:
        return dict(ellipse, omega=2.6), ('already moving', 'already pending')
    if kind in ('change_frequency', 'rescale', 'move_center') and not moving:
        return {'omega': 2.4, 'factor': 0.8, 'center': [0.1, 0.0, 1.5]}, ('at rest',)
    if kind == 'stop' and not moving:
        return {}, ('already at rest',)
    if phase == 'PENDING' and kind not in ('stop', 'check'):
        return {'omega': 2.4, 'factor': 0.9, 'center': [0.05, 0.0, 1.5]}, ('already pending',)
    return rng.choice(choices[kind])


PHASES = ('REST', 'RAMP', 'PENDING', 'PERIODIC', 'TRANSITION', 'STOPPING', 'REST_AFTER_STOP')


def enter_phase(rig: GeneratorRig, phase: str) -> None:
    """Make the valid requests that bring the generator into ``phase``."""
    gen, client = rig.gen, rig.client

    def accepted(kind: str, **values) -> None:
        ok, message = client.request(kind, **values)
        assert ok, f'{kind} {values}: {message.splitlines()[0]}'

    def running_end() -> float:
        return gen.core.plan.end_time

    if phase == 'RAMP':
        accepted('start', omega=2.6, **LAB_REQUEST)
        ramp = gen.core.plan.segments[-2]
        rig.advance(ramp.t_start + 0.3 * ramp.duration)
    elif phase == 'PENDING':
        accepted('change_frequency', omega=2.4)
    elif phase == 'PERIODIC':
        rig.advance(running_end() + 1.0)
    elif phase == 'TRANSITION':
        accepted('rescale', factor=0.9)
        change = gen.core.plan.segments[-2]
        rig.advance(change.t_start + 0.5 * change.duration)
    elif phase == 'STOPPING':
        rig.advance(running_end() + 0.5)
        accepted('stop')
        stop = gen.core.plan.segments[-2]
        rig.advance(stop.t_start + 0.5 * stop.duration)
    elif phase == 'REST_AFTER_STOP':
        rig.advance(running_end() + 0.5)


def trigger_class(needles: tuple) -> str:
    """Return the input class of a triggered request from what its rejection must say."""
    first = needles[0]
    if first in ('already moving', 'at rest', 'already at rest', 'already pending'):
        return 'triggered in the wrong phase (or with a request pending)'
    if first == 'unsafe':
        return 'triggered: a duration too short to be safe (1e-300 s)'
    if first == 'duration':
        return 'triggered: a duration beyond 600 s (1e200, 1e308 s)'
    if first == 'outside the admissible range':
        return 'triggered: omega outside the admissible range (incl. 1e308, 5e-324)'
    if first.startswith('request.') or first == 'no ellipse':
        return 'triggered: a malformed request (negative, zero, missing, parallel)'
    return 'triggered: infeasible or far-away geometry (above, outside, 1e20 m)'


def parameter_attack(rig: GeneratorRig, rng: random.Random, label: str) -> Tuple[str, str]:
    """Set a value the parameter callback must refuse; return (label, problem)."""
    from rclpy.parameter import Parameter
    key, kind, value, how = _hostile_parameter(rng)
    before = rig.request_values()
    route = rng.choice(['in-process', 'set_parameters', 'atomic']) if how == 'any' else \
        rng.choice(['set_parameters', 'atomic'])
    label += f' {route} request.{key} = {kind} {value!r:.40}'
    name = f'request.{key}'
    if route == 'in-process':
        results = [(r.successful, r.reason) for r in rig.gen.set_parameters(
            [Parameter(name, value=_python_value(kind, value))])]
    else:
        params = [raw_param(name, kind, value)]
        if route == 'atomic' and rng.random() < 0.5:
            # One good value with the bad one: atomically, neither may be set.
            good = 'omega' if key != 'omega' else 'factor'
            params.insert(0, raw_param(f'request.{good}', 'double', 1.5))
        results = rig.raw_set(params, atomic=route == 'atomic')
    successful, reason = results[-1]
    if successful:
        return label, 'accepted by the parameter callback'
    if name not in reason:
        return label, f'the refusal does not name {name}: {reason!r}'
    after = rig.request_values()
    if after != before:
        changed = sorted(k for k in after if after[k] != before.get(k))
        return label, f'refused, but request.{", request.".join(changed)} changed'
    return label, ''


def trigger_attack(rig: GeneratorRig, kind: str, values: dict, needles: tuple) -> str:
    """Set a well-formed request and trigger it; it must be rejected saying why."""
    ok, reason = rig.client.set_request(**values)
    if not ok:
        return f'the well-formed values were refused: {reason}'
    success, message = rig.client.trigger(kind)
    head = message.splitlines()[0] if message else ''
    if head.startswith('no answer'):
        return f'no answer: {head}'
    if success:
        return f'accepted: {head[:200]}'
    if kind == 'check' and not (head.startswith('rejected check:') or
                                head.startswith('infeasible')):
        return f'unexpected verdict: {head[:200]}'
    if kind != 'check' and not head.startswith(f'rejected {kind}:'):
        return f'unexpected verdict: {head[:200]}'
    if not any(n in head for n in needles):
        return f'the verdict does not say {" or ".join(needles)}: {head[:200]}'
    return ''


def refused(result: tuple, name: str) -> str:
    successful, reason = result
    if successful:
        return f'{name}: accepted'
    return ''


# ---------------------------------------------------------------------- simulator node

NS = 1_000_000_000
BASE_NS = 1000 * NS
REST = np.array([0.0, 0.0, 1.5])
NAMES = ['cable_1', 'cable_2', 'cable_3']


def setpoint(stamp_ns: int, rho, rate=(0.0, 0.0, 0.0), tau=(), names=None, sec=None,
             nanosec=None):
    from cspr_dynamic_traj.ros.messages import stamp as to_stamp
    from sensor_msgs.msg import JointState
    msg = JointState(name=list(NAMES if names is None else names))
    msg.header.stamp = to_stamp(stamp_ns)
    if sec is not None:
        msg.header.stamp.sec = sec
        msg.header.stamp.nanosec = nanosec
    msg.position = [float(x) for x in rho]
    msg.velocity = [float(x) for x in rate]
    msg.effort = [float(x) for x in tau]
    return msg


class SimulatorRig:
    """A lockstep winch simulator, a publisher node and one executor in a private context."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.logging import LoggingSeverity
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import JointState
        from cspr_dynamic_traj.ros.qos import STREAM_QOS
        from cspr_dynamic_traj.ros.winch_simulator import WinchSimulatorNode
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=new_domain_id())
        self.sim = WinchSimulatorNode(
            context=self.context,
            cli_args=['--ros-args', '--params-file', str(CONFIG / 'lab_robot.yaml')],
            parameter_overrides=[Parameter('lockstep', value=True),
                                 Parameter('command_topic', value='cable_setpoints'),
                                 Parameter('initial_position', value=REST.tolist()),
                                 Parameter('watchdog_periods', value=1e5)])
        self.sim.get_logger().set_level(LoggingSeverity.ERROR)  # hundreds of bad setpoints
        self.node = rclpy.create_node('fuzz_feeder', namespace='cspr', context=self.context,
                                      start_parameter_services=False)
        self.pub = self.node.create_publisher(JointState, 'cable_setpoints', STREAM_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.sim)
        self.executor.add_node(self.node)
        spin_until(self.executor, lambda: self.sim.count_publishers('/cspr/cable_setpoints') >= 1,
                   10.0, 'discovery')

    def send(self, msg) -> None:
        count = self.sim.commands_received + 1
        self.pub.publish(msg)
        spin_until(self.executor, lambda: self.sim.commands_received >= count, 5.0,
                   'setpoint taken by the simulator')

    def state(self) -> tuple:
        sim = self.sim
        step = sim.lockstepper
        return (sim.sim.position.tolist(), sim.sim.velocity.tolist(), sim.sim.time,
                step.command, sim.commands_accepted, step.gate.last_ns, sim.drive.origin_ns)

    def close(self) -> None:
        import rclpy
        self.executor.shutdown()
        self.sim.destroy_node()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


SETPOINT_CLASSES = {
    'names': 'names: wrong, duplicated, case, unicode, trailing space',
    'sizes': 'sizes: 0/2/4/9 names, 0-100 positions, 1/2/4/100 rates or tensions',
    'non-finite': 'NaN or inf in a length, rate or tension',
    'lengths': 'lengths <= 0 (0, -0.0, -1, -1e308, -5e-324)',
    'tensions': 'absurd tensions: |tau| >= EA (EA, 2 EA, 1e12, 1e300, 1e308, -EA, -1e308)',
    'stamp': 'stamps back (2 ms, 1 s, to 1 s, sec < 0) or jumping (1.5 s, 1e6 s, nanosec 3.9e9)'}


def bad_setpoint(rng: random.Random, stamp: int, last: int, rho, tau, ea: float) -> tuple:
    """Return (kind, label, message) of a setpoint the simulator must ignore and count."""
    choice = rng.randrange(8)
    if choice == 0:
        names = rng.choice([['a', 'b', 'c'], ['cable_1', 'cable_2', 'cable_4'],
                            ['cable_1', 'cable_1', 'cable_2'], ['', '', ''],
                            ['cable_3', 'cable_2', 'CABLE_1'], ['cäble_1', 'cable_2', 'cable_3'],
                            ['cable_1 ', 'cable_2', 'cable_3']])
        return 'names', f'names {names}', setpoint(stamp, rho, tau=tau, names=names)
    if choice == 1:
        names = rng.choice([[], ['cable_1', 'cable_2'], NAMES + ['cable_4'], NAMES * 3])
        return 'sizes', f'{len(names)} names', setpoint(stamp, rho, tau=tau, names=names)
    if choice == 2:
        which = rng.choice(['position', 'velocity', 'effort'])
        size = rng.choice([1, 2, 4, 100] + ([0] if which == 'position' else []))
        values = {'position': list(rho), 'velocity': [0.0] * 3, 'effort': list(tau)}
        values[which] = [1.0] * size
        return 'sizes', f'{which} of {size}', setpoint(
            stamp, values['position'], values['velocity'], values['effort'])
    if choice == 3:
        which = rng.randrange(3)
        values = [list(rho), [0.0] * 3, list(tau)]
        values[which][rng.randrange(3)] = rng.choice(NONFINITE)
        return 'non-finite', f'non-finite {("position", "velocity", "effort")[which]}', \
            setpoint(stamp, *values)
    if choice == 4:
        values = list(rho)
        values[rng.randrange(3)] = rng.choice([0.0, -0.0, -1.0, -1e308, -5e-324])
        return 'lengths', f'lengths {values}', setpoint(stamp, values, tau=tau)
    if choice == 5:
        values = list(tau)
        values[rng.randrange(3)] = rng.choice([1e308, 1e300, 1e12, ea, 2.0 * ea, -ea, -1e308])
        return 'tensions', f'tensions {values}', setpoint(stamp, rho, tau=values)
    step = rng.choice([-2 * NS // 1000, -NS, -last + NS, 1_500_000_000, 10 ** 6 * NS, 'sec<0',
                       'nanosec'])
    if step == 'sec<0':
        return 'stamp', 'stamp sec -5', setpoint(0, rho, tau=tau, sec=-5, nanosec=0)
    if step == 'nanosec':
        sec, _ = divmod(last, NS)
        msg = setpoint(0, rho, tau=tau, sec=sec, nanosec=3_900_000_000)
        return 'stamp', 'stamp nanosec 3.9e9', msg
    return 'stamp', f'stamp {step * 1e-9:+g} s', setpoint(last + step, rho, tau=tau)


# ---------------------------------------------------------------------------- bag files

BAG_TOPIC = '/cspr/cable_setpoints'
RANDOM_BYTES = 'random bytes (0-4096; 40 % after the MCAP magic; a 2^64-byte header)'
BAG_MESSAGES = 150


def good_bag(path: Path) -> Path:
    with BagWriter(path, chunk_size=1024) as writer:
        writer.add_topic(BAG_TOPIC, 'sensor_msgs/msg/JointState',
                         bag_qos.to_yaml([bag_qos.make_profile()]))
        for i in range(BAG_MESSAGES):
            stamp = 10 ** 9 + i * 10 ** 6
            writer.write(BAG_TOPIC, joint_state_cdr(stamp, (1.0 + i * 1e-3, 2.0, 2.0)), stamp)
    return next(path.glob('*.mcap'))


def chunk_ends(mcap_path: Path) -> Tuple[int, List[Tuple[int, int]]]:
    """Return the header's end offset and (end offset, last log time) of every chunk."""
    from mcap.reader import make_reader
    data = mcap_path.read_bytes()
    header_end = 17 + int.from_bytes(data[9:17], 'little')
    with open(mcap_path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    ends = sorted((c.chunk_start_offset + c.chunk_length, c.message_end_time)
                  for c in summary.chunk_indexes)
    return header_end, ends


def foreign_mcap(path: Path, profile: str, schema: Optional[tuple], encoding: str,
                 data: bytes, topic: str = BAG_TOPIC) -> Path:
    from mcap.writer import Writer
    with open(path, 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile=profile, library='fuzz')
        schema_id = writer.register_schema(*schema) if schema else 0
        channel = writer.register_channel(topic=topic, message_encoding=encoding,
                                          schema_id=schema_id)
        for i in range(5):
            writer.add_message(channel_id=channel, log_time=10 ** 9 + i * 10 ** 6, data=data,
                               publish_time=10 ** 9 + i * 10 ** 6)
        writer.finish()
    return path


def make_bag_inputs(root: Path) -> dict:
    """Build the hostile bag inputs in ``root``: the cases, the good bag, a few picks."""
    rng = random.Random(f'{SEED}-bags')
    good = good_bag(root / 'good')
    data = good.read_bytes()
    header_end, ends = chunk_ends(good)
    inputs = {'out': str(root / 'plots'), 'good': good, 'header_end': header_end, 'ends': ends,
              'cases': []}
    cases = inputs['cases']
    for i in range(25):
        size = rng.choice([0, 1, 8, 9, 100, 4096])
        raw = rng.randbytes(size)
        if rng.random() < 0.4:
            raw = b'\x89MCAP0\r\n' + raw
        path = root / f'random_{i}.mcap'
        path.write_bytes(raw)
        cases.append(('random bytes', path, 'error', None, RANDOM_BYTES))
    huge = root / 'huge_header_length.mcap'
    huge.write_bytes(b'\x89MCAP0\r\n\x01' + b'\xff' * 8 + rng.randbytes(100))
    cases.append(('a header record claiming 2^64 bytes', huge, 'error', None, RANDOM_BYTES))
    inputs['random'] = str(root / 'random_0.mcap')
    # Cuts before the footer (the reader stops at a complete footer, trailing magic or not).
    offsets = sorted(set(rng.sample(range(1, len(data) - 40), 36) + [0, 4, 8, header_end]))
    for offset in offsets:
        directory = root / f'cut_{offset}'
        directory.mkdir()
        path = directory / good.name
        path.write_bytes(data[:offset])
        (directory / 'metadata.yaml').write_bytes((good.parent / 'metadata.yaml').read_bytes())
        complete = [end_time for end, end_time in ends if end <= offset]
        if complete:
            expected = sum(1 for i in range(BAG_MESSAGES)
                           if 10 ** 9 + i * 10 ** 6 <= complete[-1])
            cases.append((f'cut at {offset}', directory, 'warning', expected,
                          'real bag cut at a random offset after complete chunks'))
            inputs['cut'] = str(directory)
        else:
            cases.append((f'cut at {offset}', directory, 'error', None,
                          'real bag cut at a random offset before a complete chunk'))
    foreign = [
        ('json profile', foreign_mcap(root / 'json.mcap', '', ('Foo', 'jsonschema', b'{}'),
                                      'json', b'{"a": 1}')),
        ('protobuf', foreign_mcap(root / 'proto.mcap', 'protobuf',
                                  ('pkg.Msg', 'protobuf', b'\x00'), 'protobuf', b'\x08\x01')),
        ('ros2 bag, json-encoded channel', foreign_mcap(
            root / 'jsonros.mcap', 'ros2', ('sensor_msgs/msg/JointState', 'ros2msg', b''),
            'json', b'{"position": [1, 2, 3]}')),
        ('no schema', foreign_mcap(root / 'noschema.mcap', 'ros2', None, 'cdr',
                                   b'\x00\x01\x00\x00')),
        ('unknown message type', foreign_mcap(root / 'unknown.mcap', 'ros2',
                                              ('foo_msgs/msg/Bar', 'ros2msg', b'int32 x'),
                                              'cdr', b'\x00\x01\x00\x00\x05\x00\x00\x00'))]
    for label, path in foreign:
        cases.append((label, path, 'error', None, 'valid MCAP, foreign content'))
    chatter = foreign_mcap(root / 'chatter.mcap', 'ros2', ('std_msgs/msg/String', 'ros2msg',
                                                           b'string data'),
                           'cdr', b'\x00\x01\x00\x00\x03\x00\x00\x00hi\x00', '/chatter')
    cases.append(('a ROS bag with none of the plotted topics', chatter, 'plot-error', None,
                  'valid MCAP, foreign content'))
    empties = {'empty .mcap': b'', 'empty file.bag': b''}
    for label, content in empties.items():
        path = root / label.replace(' ', '_')
        path.write_bytes(content)
        cases.append((label, path, 'error', None, 'empty files'))
    layouts = {
        'empty directory': {},
        'directory without metadata': {'x.txt': b'not a bag'},
        'empty metadata.yaml': {'metadata.yaml': b''},
        'junk metadata.yaml': {'metadata.yaml': b'{{{ :'},
        'metadata.yaml of the wrong shape': {'metadata.yaml':
                                             b'rosbag2_bagfile_information: {relative_file_'
                                             b'paths: 5}\n'},
        'metadata listing a missing file': {'metadata.yaml': (good.parent / 'metadata.yaml')
                                            .read_bytes()},
        'two .mcap files, no metadata': {'a.mcap': data, 'b.mcap': data},
        'metadata.yaml is a directory': {'metadata.yaml/': None},
        'a subdirectory only': {'sub/': None},
    }
    for label, files in layouts.items():
        directory = root / label.replace(' ', '_').replace('/', '_')
        directory.mkdir()
        for name, content in files.items():
            if name.endswith('/'):
                (directory / name.rstrip('/')).mkdir()
            else:
                (directory / name).write_bytes(content)
        cases.append((label, directory, 'error', None,
                      'directories without a usable bag (no or broken metadata)'))
    inputs['no_metadata'] = str(root / 'directory_without_metadata')
    loop = root / 'symlink_loop'
    os.symlink(loop, loop)
    cases.append(('a symlink loop', loop, 'error', None, 'missing path, symlink loop'))
    cases.append(('a missing path', root / 'missing', 'error', None, 'missing path, symlink loop'))
    return inputs


def bag_problem(command: str, outcome: Outcome, path: Path, expect: str,
                count: Optional[int]) -> str:
    err = outcome.err
    if outcome.crash:
        return 'crash: ' + last_line(outcome.crash)
    if 'Traceback' in err:
        return 'traceback on stderr'
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith(f'cspr-traj {command}: error: ')]
    if expect == 'error' or (expect == 'plot-error' and command == 'plot'):
        if outcome.rc != 2:
            return f'exit {outcome.rc}, expected 2: {err[:200]!r}'
        if len(errors) != 1:
            return f'{len(errors)} error lines: {err[:300]!r}'
        others = [line for line in lines if line not in errors and not (
            line.startswith(f'cspr-traj {command}: warning: ') or
            line.startswith(f'cspr-traj {command}: skipped '))]
        if others:
            return f'stray stderr lines: {others[:2]!r}'
        if str(path) not in errors[0]:
            return f'the error does not name {path}: {errors[0][:200]!r}'
        return ''
    if outcome.rc != 0:
        return f'exit {outcome.rc}, expected 0: {err[:300]!r}'
    if expect == 'warning':
        if not any(line.startswith(f'cspr-traj {command}: warning: ') and str(path) in line
                   for line in lines):
            return f'no warning naming {path}: {err[:300]!r}'
        if command == 'replay':
            found = re.search(r'published (\d+) messages', err)
            if not found or int(found.group(1)) != count:
                return f'published {found and found.group(1)}, the complete chunks hold {count}'
    return ''
