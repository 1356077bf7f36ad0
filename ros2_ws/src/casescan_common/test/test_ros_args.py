"""``-p name:=value`` as rcl parses it: every value keeps its type (rcl's parser as the oracle)."""
from __future__ import annotations

import pytest

from casescan_common.core.ros_args import param_arg, ros_args

VALUES = {
    'a_float': 1.0, 'small': 1e-05, 'negative': -0.25, 'an_int': 5, 'yes': True, 'no': False,
    'text': 'workpiece', 'number_text': '1.0', 'bool_text': 'true', 'empty': '',
    'quote': "it's", 'path': '/tmp/a b/c.stl', 'floats': [0.1, 2.0, -3.5], 'ints': [1, 2],
    'strings': ['points', 'io/state'], 'bools': [True, False],
}


def overrides(argv: list[str]) -> dict:
    """Parameter overrides rcl parsed from ``argv`` (no node, no discovery)."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(args=argv, context=context)
    try:
        node = rclpy.create_node('casescan_args_probe', context=context,
                                 automatically_declare_parameters_from_overrides=True)
        try:
            return {name: (p.type_, p.value) for name, p in node._parameters.items()
                    if name in VALUES or name in ('a', 'b')}
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_values_keep_their_type_and_value() -> None:
    from rclpy.parameter import Parameter

    got = overrides(['prog', *ros_args(params=VALUES)])
    assert set(got) == set(VALUES)
    for name, value in VALUES.items():
        kind, parsed = got[name]
        assert kind == Parameter.Type.from_parameter_value(value), name
        assert list(parsed) == value if isinstance(value, list) else parsed == value, name


def test_namespace_files_and_extra_order(tmp_path) -> None:
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    a: 1.5\n    b: 2\n')
    argv = ros_args(namespace='/ns', params_files=[str(params)], params={'a': 3.0},
                    extra=['-r', 'x:=y'])
    assert argv == ['--ros-args', '-r', 'x:=y', '-r', '__ns:=/ns', '--params-file',
                    str(params), '-p', 'a:=3.0']
    got = overrides(['prog', *argv])
    assert got['a'][1] == 3.0 and got['b'][1] == 2   # -p after the file wins
    assert ros_args() == []


@pytest.mark.parametrize('bad', [None, {'a': 1}, b'x', [[1]]])
def test_other_types_are_refused(bad) -> None:
    with pytest.raises(TypeError, match='is not a bool, int, float or str'):
        param_arg('x', bad)
