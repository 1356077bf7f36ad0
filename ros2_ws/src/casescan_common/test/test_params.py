"""Parameter tables: the types rclpy infers, the descriptors a node declares, the reference."""
from __future__ import annotations

import pytest

from casescan_common.core.params import (ParamSpec, check_table, parameter_table,
                                         parameter_type, reference_page)

SPECS = (
    ParamSpec('rate', 10.0, 'steady rate, Hz', (0.1, 100.0)),
    ParamSpec('depth', 1000, 'history depth', (1, 100000), read_only=True),
    ParamSpec('mode', 'pause', 'after the grace time', choices=('pause', 'fault')),
    ParamSpec('flag', True, 'watchdog on'),
    ParamSpec('angles', [0.1, 0.2], 'per ring, rad'),
    ParamSpec('topics', ['points', 'io/state'], 'recorded topics', constraints='relative'),
    ParamSpec('none', [], 'an empty list'),
)


@pytest.mark.parametrize('value', [True, 3, 2.5, 'x', [True], [1, 2], [1.0], ['a'], [],
                                   [1, 2.0], [b'a']])
def test_type_is_the_one_rclpy_infers(value) -> None:
    from rclpy.parameter import Parameter

    try:
        expected = Parameter.Type.from_parameter_value(value).name.lower()
    except TypeError:
        with pytest.raises(TypeError):
            parameter_type(value)
        return
    assert parameter_type(value) == expected


def test_declared_descriptors_are_the_table() -> None:
    import rclpy

    from casescan_common.params import declare_parameters

    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    try:
        node = rclpy.create_node('casescan_params_probe', context=context)
        declare_parameters(node, SPECS)
        for spec in SPECS:
            d = node.describe_parameter(spec.name)
            assert d.description == spec.description
            assert d.read_only == spec.read_only
            assert d.type == ('not set', 'bool', 'integer', 'double', 'string', 'byte_array',
                              'bool_array', 'integer_array', 'double_array',
                              'string_array').index(spec.type)
            assert d.additional_constraints == spec.additional_constraints
            ranges = list(d.floating_point_range) + list(d.integer_range)
            assert [(r.from_value, r.to_value) for r in ranges] == \
                ([spec.range] if spec.range else [])
            value = node.get_parameter(spec.name).value
            assert (list(value) if isinstance(value, (list, tuple)) else value) == spec.default \
                or (spec.default == [] and len(value) == 0)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_check_table_finds_the_mistakes() -> None:
    assert check_table(SPECS) == []
    bad = (ParamSpec('a', 1.0, 'x', (2.0, 3.0)), ParamSpec('a', 1.0, 'y'),
           ParamSpec('b', 'z', 'w', choices=('p', 'q')), ParamSpec('c', 'x', '', (0, 1)),
           ParamSpec('d', None, 'no type'))
    problems = check_table(bad)
    assert len(problems) == 6, problems
    assert any('outside its range' in p for p in problems)
    assert any('declared twice' in p for p in problems)
    assert any('not one of' in p for p in problems)
    assert any('no description' in p for p in problems)
    assert any('range (0, 1) on a string' in p for p in problems)
    assert any('no ROS parameter type' in p for p in problems)


def test_reference_table_rows() -> None:
    table = parameter_table(SPECS).splitlines()
    assert table[0] == '| name | type | default | range | read-only | description |'
    assert len(table) == 2 + len(SPECS)
    assert table[2] == '| `rate` | double | `10.0` | 0.1 … 100.0 |  | steady rate, Hz |'
    assert table[3] == '| `depth` | integer | `1000` | 1 … 100000 | yes | history depth |'
    assert table[4] == ("| `mode` | string | `'pause'` | `pause`, `fault` |  | "
                        'after the grace time |')
    assert table[7] == ("| `topics` | string_array | `['points', 'io/state']` |  |  | "
                        'recorded topics (relative) |')
    page = reference_page('`x` parameters', 'Intro.', SPECS, 'python tools/gen.py')
    assert page.startswith('# `x` parameters\n') and 'python tools/gen.py' in page
