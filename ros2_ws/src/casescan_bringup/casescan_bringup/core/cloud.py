"""PointCloud2 layout checks and field extraction, on any object shaped like the message.

Works on messages deserialized by rosbags (or rclpy): attributes ``height``, ``width``,
``fields`` (``name``, ``offset``, ``datatype``, ``count``), ``is_bigendian``, ``point_step``,
``row_step`` and ``data`` (bytes-like). No ROS import.
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

#: sensor_msgs/PointField datatypes -> numpy type codes.
POINT_FIELD_TYPES = {1: 'i1', 2: 'u1', 3: 'i2', 4: 'u2', 5: 'i4', 6: 'u4', 7: 'f4', 8: 'f8'}


def cloud_problem(msg: Any) -> Optional[str]:
    """Say what is wrong with the declared layout of a PointCloud2, or None when it is sound.

    Checks: ``row_step >= width * point_step``, ``len(data) == height * row_step``, every field
    has a known datatype and lies inside ``point_step``.

    :param msg: PointCloud2-shaped message.
    :returns: a sentence describing the first problem found, or None.
    """
    height, width = int(msg.height), int(msg.width)
    step, row_step = int(msg.point_step), int(msg.row_step)
    size = len(msg.data)
    if width * height and step <= 0:
        return f'point_step is {step} for {width * height} points'
    if row_step < width * step:
        return f'row_step {row_step} < width {width} x point_step {step}'
    if size != height * row_step:
        return (f'data has {size} bytes, height {height} x row_step {row_step} = '
                f'{height * row_step}')
    for f in msg.fields:
        code = POINT_FIELD_TYPES.get(int(f.datatype))
        if code is None:
            return f'field {f.name!r} has unknown datatype {f.datatype}'
        end = int(f.offset) + np.dtype(code).itemsize * max(1, int(f.count))
        if end > step:
            return f'field {f.name!r} ends at byte {end} > point_step {step}'
    return None


def cloud_fields(msg: Any, names: tuple[str, ...] = ('x', 'y', 'z')) -> dict[str, np.ndarray]:
    """Extract named scalar fields of a sound PointCloud2 as flat arrays (vectorised).

    :param msg: PointCloud2-shaped message that passes :func:`cloud_problem`.
    :param names: fields to extract; those the cloud lacks are left out of the result.
    :returns: name -> array of shape (height * width,), in the field's own dtype.
    :raises ValueError: when the layout is unsound (see :func:`cloud_problem`).
    """
    problem = cloud_problem(msg)
    if problem:
        raise ValueError(f'malformed PointCloud2: {problem}')
    height, width = int(msg.height), int(msg.width)
    step, row_step = int(msg.point_step), int(msg.row_step)
    order = '>' if msg.is_bigendian else '<'
    wanted = {f.name: f for f in msg.fields if f.name in names}
    if not wanted or width * height == 0:
        return {n: np.zeros(0, dtype=POINT_FIELD_TYPES[int(f.datatype)])
                for n, f in wanted.items()}
    dtype = np.dtype({
        'names': list(wanted),
        'formats': [order + POINT_FIELD_TYPES[int(f.datatype)] for f in wanted.values()],
        'offsets': [int(f.offset) for f in wanted.values()],
        'itemsize': step})
    raw = np.frombuffer(memoryview(msg.data), dtype=np.uint8)
    rows = raw.reshape(height, row_step)[:, :width * step]
    points = np.ascontiguousarray(rows).view(dtype).reshape(-1)
    return {n: points[n].astype(points[n].dtype.newbyteorder('='), copy=True) for n in wanted}
