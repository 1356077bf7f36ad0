"""Every casescan_msgs type round-trips through a real rclpy publisher and subscriber.

Each message (and each service request/response and action goal/result/feedback) is filled
with non-default values of every field, published, received by a subscription in the same
graph and compared field by field.
"""
from __future__ import annotations

import importlib
import math
from pathlib import Path
from typing import Any

import pytest
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

MSGS_DIR = Path(__file__).resolve().parents[1] / 'ros2_ws/src/casescan_msgs'


def _interface_types() -> list[tuple[str, Any]]:
    out = []
    for path in sorted((MSGS_DIR / 'msg').glob('*.msg')):
        mod = importlib.import_module('casescan_msgs.msg')
        out.append((path.stem, getattr(mod, path.stem)))
    for path in sorted((MSGS_DIR / 'srv').glob('*.srv')):
        srv = getattr(importlib.import_module('casescan_msgs.srv'), path.stem)
        out += [(path.stem + '.Request', srv.Request), (path.stem + '.Response', srv.Response)]
    for path in sorted((MSGS_DIR / 'action').glob('*.action')):
        act = getattr(importlib.import_module('casescan_msgs.action'), path.stem)
        out += [(path.stem + '.' + part, getattr(act, part))
                for part in ('Goal', 'Result', 'Feedback')]
    return out


def _value_for(field_type: str, seed: int) -> Any:
    """A non-default value of a ROS field type (seeded, so two calls are equal)."""
    base = field_type.split('<')[0]
    if base.startswith('sequence'):
        inner = field_type[field_type.index('<') + 1:field_type.rindex('>')].split(',')[0]
        return [_value_for(inner, seed + k) for k in range(3)]
    if '[' in base:  # fixed-size array, e.g. double[36]
        inner, size = base[:-1].split('[')
        return [_value_for(inner, seed + k) for k in range(int(size))]
    if base == 'boolean':
        return seed % 2 == 0
    if base in ('float', 'double'):
        return 0.25 * (seed + 1)
    if base == 'octet':  # rclpy holds an octet as a one-byte bytes object
        return bytes([(seed * 7 + 1) % 200])
    if base in ('uint8', 'char', 'byte'):
        return (seed * 7 + 1) % 200
    if base.startswith(('int', 'uint')):
        return (seed * 13 + 2) % 30000
    if base == 'string':
        return f'value-{seed}'
    cls = _message_class(base)
    return _filled(cls, seed)


def _message_class(type_name: str) -> Any:
    pkg, name = type_name.split('/')
    return getattr(importlib.import_module(pkg + '.msg'), name)


def _filled(cls: Any, seed: int = 1) -> Any:
    msg = cls()
    for k, (name, field_type) in enumerate(cls.get_fields_and_field_types().items()):
        setattr(msg, name, _value_for(field_type, seed + 5 * k))
    return msg


def _assert_equal(a: Any, b: Any, path: str) -> None:
    if hasattr(a, 'get_fields_and_field_types'):
        for name in a.get_fields_and_field_types():
            _assert_equal(getattr(a, name), getattr(b, name), f'{path}.{name}')
    elif isinstance(a, (list, tuple)) or hasattr(a, 'tolist'):
        la, lb = list(a), list(b)
        assert len(la) == len(lb), path
        for i, (x, y) in enumerate(zip(la, lb)):
            _assert_equal(x, y, f'{path}[{i}]')
    elif isinstance(a, float):
        assert math.isclose(a, b, rel_tol=1e-6), f'{path}: {a} != {b}'
    else:
        assert a == b, f'{path}: {a!r} != {b!r}'


TYPES = _interface_types()


def test_every_interface_file_is_covered() -> None:
    """The list covers all .msg/.srv/.action files (7 messages, 2 services, 1 action)."""
    names = {n.split('.')[0] for n, _ in TYPES}
    files = {p.stem for d in ('msg', 'srv', 'action') for p in (MSGS_DIR / d).glob('*.*')}
    assert names == files
    assert len(TYPES) >= 7 + 2 * 2 + 3


@pytest.mark.parametrize('name,cls', TYPES, ids=[n for n, _ in TYPES])
def test_round_trip(ros_node, name: str, cls: Any) -> None:
    """Publish a fully filled message and receive an equal one."""
    qos = QoSProfile(depth=5, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    topic = 'roundtrip_' + name.replace('.', '_').lower()
    received: list[Any] = []
    pub = ros_node.node.create_publisher(cls, topic, qos)
    ros_node.node.create_subscription(cls, topic, received.append, qos)
    sent = _filled(cls, seed=3)
    assert ros_node.spin_until(lambda: pub.get_subscription_count() > 0, 10.0)
    pub.publish(sent)
    assert ros_node.spin_until(lambda: bool(received), 10.0), f'{name} not received'
    _assert_equal(sent, received[0], name)


def test_constants_upper_case_fields_lower_snake() -> None:
    """Constants are UPPER_CASE and fields lower_snake_case in every definition file."""
    import re
    for path in MSGS_DIR.glob('*/*.*'):
        if path.suffix not in ('.msg', '.srv', '.action'):
            continue
        for line in path.read_text().splitlines():
            line = line.split('#')[0].strip()
            if not line or line == '---':
                continue
            parts = line.split()
            name = parts[1].split('=')[0]
            if '=' in line.split()[1] or (len(parts) > 2 and parts[2].startswith('=')):
                assert re.fullmatch(r'[A-Z][A-Z0-9_]*', name), f'{path.name}: {name}'
            else:
                assert re.fullmatch(r'[a-z][a-z0-9_]*', name), f'{path.name}: {name}'


def test_tf2_msgs_is_the_standard_type() -> None:
    """tf2_msgs/msg/TFMessage (ours from ros2_ws/fallback, or the system's) has the type hash
    of ROS 2 Jazzy's definition (rosbags' Jazzy typestore is the independent reference)."""
    import json

    from ament_index_python.packages import get_package_share_directory
    from rosbags.typesys import Stores, get_typestore
    from tf2_msgs.msg import TFMessage

    share = Path(get_package_share_directory('tf2_msgs'))
    built = json.loads((share / 'msg' / 'TFMessage.json').read_text())
    reference = get_typestore(Stores.ROS2_JAZZY).hash_rihs01('tf2_msgs/msg/TFMessage')
    assert built['type_hashes'][0]['hash_string'] == reference
    assert TFMessage.get_fields_and_field_types() == {
        'transforms': 'sequence<geometry_msgs/TransformStamped>'}
