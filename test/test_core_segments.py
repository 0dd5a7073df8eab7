"""Segment.to_dict / from_dict: the one serialisation of a segment, laws included."""

import json
import math

from cspr_dynamic_traj.core import InvalidInput
from cspr_dynamic_traj.core import transitions as tr
from cspr_dynamic_traj.core.plan import plan_sequence
from cspr_dynamic_traj.core.segments import Segment, SHAPE_KEYS
from cspr_dynamic_traj.report import to_json
import numpy as np
import pytest
from transition_cases import fig2
import yaml

STEPS = [{'start': {}}, {'hold': {'periods': 1}}, {'change_frequency': {'omega': 2.5}},
         {'rescale': {'factor': 1.2}}, {'move_center': {'center': [-0.8, 1.1, -2.1]}},
         {'stop': {}}]


def _same(a, b):
    """Whether two segments have the same fields, arrays compared exactly."""
    for name in ('kind', 't_start', 'duration', 'scale0', 'scale1', 'omega0', 'omega1', 'psi0',
                 'law', 'frequency_law'):
        if getattr(a, name) != getattr(b, name):
            return False
    return all(np.array_equal(getattr(a, n), getattr(b, n))
               for n in ('p_dc', 'p_ds', 'center0', 'center1')) and a.report == b.report


@pytest.mark.parametrize('laws', [{}, {'law': 'septic', 'frequency_law': 'lspb'}])
def test_round_trip_through_json_and_yaml(laws):
    """to_dict -> JSON or YAML -> from_dict gives the same segment, evaluating identically."""
    robot, circle = fig2()
    plan = plan_sequence(robot, circle, 2.0, STEPS, tr.Options(**laws))
    for segment in plan.segments:
        data = segment.to_dict()
        assert set(SHAPE_KEYS) <= set(data) and data['phase'] == segment.phase
        for text, load in ((to_json(data), json.loads),
                           (yaml.safe_dump(data, sort_keys=False), yaml.safe_load)):
            again = Segment.from_dict(load(text))
            assert _same(again, segment), segment.kind
            if math.isfinite(segment.duration):
                t = segment.t_start + np.linspace(0.0, segment.duration, 97)
                for x, y in zip(again.at(t), segment.at(t)):
                    np.testing.assert_array_equal(x, y)
    kinds = {s.kind: s for s in plan.segments}
    expected = laws.get('frequency_law', 'quintic')
    assert kinds['change_frequency'].to_dict()['frequency_law'] == expected


def test_from_dict_names_what_is_missing_or_wrong():
    """A status without its laws, or with a bad one, is refused naming the key."""
    robot, circle = fig2()
    data = plan_sequence(robot, circle, 2.0, STEPS[:3]).segments[3].to_dict()
    for key in ('law', 'frequency_law', 'p_dc', 'center'):
        broken = {k: v for k, v in data.items() if k != key}
        with pytest.raises(InvalidInput, match=f'segment.{key}: missing'):
            Segment.from_dict(broken)
    for key, value, needle in (('frequency_law', 'cubic', 'lspb, quintic, septic'),
                               ('law', 'lspb', 'quintic, septic'), ('kind', 'jump', 'rest'),
                               ('omega', [2.0], 'omega0'), ('psi0', '0.3', 'segment.psi0')):
        with pytest.raises(InvalidInput, match=needle):
            Segment.from_dict({**data, key: value})
    with pytest.raises(InvalidInput, match='segment: got list'):
        Segment.from_dict([data])


def test_segments_are_built_by_keyword_and_immutable():
    """No positional construction; read-only vectors and report; with_report copies."""
    robot, circle = fig2()
    segment = plan_sequence(robot, circle, 2.0, STEPS).segments[1]
    with pytest.raises(TypeError):
        Segment('rest', 0.0, 1.0, *([np.zeros(3)] * 4), 0.0, 0.0, 0.0, 0.0, 0.0)
    for name in ('p_dc', 'p_ds', 'center0', 'center1'):
        with pytest.raises(ValueError):
            getattr(segment, name)[0] = 1.0
    with pytest.raises(TypeError):
        segment.report['bound'] = 0.0
    extended = segment.with_report({'reason': 'why'})
    assert extended.report['reason'] == 'why' and 'reason' not in segment.report
    assert _same(extended.with_report({}), extended)
