"""The one module of casescan_bringup that knows both core types and ROS (rclpy, messages)."""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Iterable

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .core.bag import TopicSpec, make_typestore
from .core.sessionconf import casing_parameters
from .errors import RecorderError


def qos_of(spec: TopicSpec) -> QoSProfile:
    """Return the rclpy QoS profile to subscribe a recorded topic with.

    :param spec: the topic's specification.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=int(spec.depth),
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == 'reliable'
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


def message_class(msgtype: str) -> Any:
    """Return the Python message class of a ROS type name ``pkg/msg/Type``.

    :raises RecorderError: when the name is malformed or the package/type is not installed.
    """
    parts = msgtype.split('/')
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise RecorderError(f'message type must look like pkg/msg/Type, got {msgtype!r}')
    try:
        module = importlib.import_module(f'{parts[0]}.msg')
        return getattr(module, parts[2])
    except (ImportError, AttributeError) as exc:
        raise RecorderError(f'message type {msgtype!r} is not installed: {exc}') from exc


def typestore_for(msgtypes: Iterable[str]) -> Any:
    """Return a rosbags typestore: ROS 2 Jazzy plus the packages of ``msgtypes`` it lacks.

    Message definitions come from ``share/<pkg>/msg/*.msg`` found through the ament index.

    :raises RecorderError: when a package is neither in Jazzy's store nor installed.
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    base = make_typestore()
    missing = sorted({t.split('/')[0] for t in msgtypes if t not in base.fielddefs})
    dirs = []
    for package in missing:
        try:
            dirs.append((package, Path(get_package_share_directory(package)) / 'msg'))
        except PackageNotFoundError as exc:
            raise RecorderError(f'message package {package!r} not in the ament index') from exc
    try:
        return make_typestore(dirs) if dirs else base
    except Exception as exc:
        raise RecorderError(f'cannot load message definitions of {missing}: {exc}') from exc


def plan_request(config: dict[str, Any]) -> Any:
    """Return the ``plan_scan`` request of a session (casing, scanner, method, options).

    :param config: the runner's validated configuration (:mod:`.core.sessionconf`).
    """
    from casescan_msgs.srv import PlanScan

    s = config['session']
    req = PlanScan.Request()
    for key, value in casing_parameters(config).items():
        setattr(req.casing, key, value)
    req.casing.frame_id = 'workpiece'
    for key, value in (config.get('scanner') or {}).items():
        setattr(req.scanner, key, float(value))
    req.scanner.point_rate = float(s['point_rate'])
    req.speed = float(s['speed'])
    req.adjust_time = float(s['adjust_time'])
    req.method = s['method']
    req.deflection_angles = [float(a) for a in s.get('deflection_angles') or []]
    req.deflection_margin = float(s.get('deflection_margin', 0.0))
    req.compensate_overlap = bool(s.get('compensate_overlap', True))
    req.surfaces = s['surfaces']
    req.publish = True
    return req
