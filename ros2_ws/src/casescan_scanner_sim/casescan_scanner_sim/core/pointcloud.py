"""PointCloud2 wire layout of scanner frames, without ROS imports.

A ``sensor_msgs/PointCloud2`` carries its points as one byte blob of ``width * height``
records of ``point_step`` bytes, described by ``PointField`` entries (name, byte offset,
datatype, count). This module builds that layout for the scanner's points and packs a
frame into it through one numpy structured array (no per-point Python), so the node's
conversion only copies :attr:`PointCloudLayout.fields` and the bytes into the message.

Layout (little-endian): ``x, y, z`` float32 (m, frame of the points), ``intensity``
float32, optionally ``normal_x, normal_y, normal_z`` float32, then ``ring`` uint16
(laser line index), and 2 bytes of padding so that every record, and thus every float,
stays 4-byte aligned: ``point_step`` is 20 bytes, 32 with normals (PointCloud2 allows
``point_step`` to exceed the sum of the fields).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from casescan_scanner_sim.errors import PointCloudError

#: ``sensor_msgs/PointField`` datatype constants (values of the message definition).
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)

_NUMPY_OF_DATATYPE = {INT8: '<i1', UINT8: '<u1', INT16: '<i2', UINT16: '<u2',
                      INT32: '<i4', UINT32: '<u4', FLOAT32: '<f4', FLOAT64: '<f8'}


@dataclass(frozen=True)
class PointFieldSpec:
    """One ``sensor_msgs/PointField``: name, byte offset, datatype constant, count."""

    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass(frozen=True)
class PointCloudLayout:
    """Record layout of the scanner's PointCloud2.

    :ivar fields: the ``PointField`` entries in record order.
    :ivar point_step: bytes per point.
    :ivar dtype: the matching numpy structured dtype (``itemsize == point_step``).
    :ivar is_bigendian: always ``False`` (little-endian records).
    """

    fields: Tuple[PointFieldSpec, ...]
    point_step: int
    dtype: np.dtype
    is_bigendian: bool = False

    @property
    def names(self) -> Tuple[str, ...]:
        """Field names in record order."""
        return tuple(f.name for f in self.fields)

    def row_step(self, n_points: int) -> int:
        """Return the bytes of one row of ``n_points`` points (``point_step * n``)."""
        return self.point_step * int(n_points)


def make_layout(with_normals: bool = False) -> PointCloudLayout:
    """Build the layout ``x y z intensity [normal_x normal_y normal_z] ring``.

    :param with_normals: include the three float32 normal fields.
    :returns: the :class:`PointCloudLayout`.
    """
    names = ['x', 'y', 'z', 'intensity']
    if with_normals:
        names += ['normal_x', 'normal_y', 'normal_z']
    specs = []
    offset = 0
    for name in names:
        specs.append(PointFieldSpec(name, offset, FLOAT32))
        offset += 4
    specs.append(PointFieldSpec('ring', offset, UINT16))
    offset += 4                                   # 2 bytes of ring + 2 of padding
    dtype = np.dtype({'names': [s.name for s in specs],
                      'formats': [_NUMPY_OF_DATATYPE[s.datatype] for s in specs],
                      'offsets': [s.offset for s in specs], 'itemsize': offset})
    return PointCloudLayout(tuple(specs), offset, dtype)


#: Default layouts (without / with normals).
LAYOUT = make_layout(False)
LAYOUT_WITH_NORMALS = make_layout(True)


def pack(points: np.ndarray, intensity: np.ndarray, ring: np.ndarray,
         normals: Optional[np.ndarray] = None,
         layout: Optional[PointCloudLayout] = None,
         out: Optional[np.ndarray] = None) -> np.ndarray:
    """Pack a frame into one contiguous structured array of the PointCloud2 layout.

    ``bytes(result)`` or ``result.view(np.uint8)`` is the message's ``data``; the
    array's ``nbytes`` equals ``layout.point_step * M``.

    :param points: ``(M, 3)`` points (m; written as float32).
    :param intensity: ``(M,)`` intensities (written as float32).
    :param ring: ``(M,)`` laser line indices (written as uint16).
    :param normals: ``(M, 3)`` unit normals, required when the layout has normal fields.
    :param layout: target layout (default: with normals iff ``normals`` is given).
    :param out: optional reusable structured array of the layout's dtype with at least
        ``M`` records; the result is then a view of its first ``M`` records.
    :returns: ``(M,)`` structured array (C-contiguous, little-endian records).
    :raises PointCloudError: on shape mismatches or a missing normal array.
    """
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] != 3:
        raise PointCloudError(f'points must be (M, 3), got {p.shape}')
    m = p.shape[0]
    inten = np.asarray(intensity)
    rings = np.asarray(ring)
    if inten.shape != (m,) or rings.shape != (m,):
        raise PointCloudError(f'intensity and ring must be ({m},), got {inten.shape} and '
                              f'{rings.shape}')
    if layout is None:
        layout = LAYOUT if normals is None else LAYOUT_WITH_NORMALS
    has_normals = 'normal_x' in layout.names
    if has_normals:
        if normals is None:
            raise PointCloudError('the layout has normal fields but no normals were given')
        nrm = np.asarray(normals)
        if nrm.shape != (m, 3):
            raise PointCloudError(f'normals must be ({m}, 3), got {nrm.shape}')
    if out is None:
        rec = np.zeros(m, dtype=layout.dtype)             # padding bytes are zero
    else:
        if out.dtype != layout.dtype or out.ndim != 1 or out.shape[0] < m:
            raise PointCloudError(f'out must be a 1-D array of the layout dtype with >= {m} '
                                  'records')
        rec = out[:m]
    # a (M, k) float32 view of the float fields writes x, y, z (and normals) in one copy
    floats = np.ndarray((m, 4), dtype='<f4', buffer=rec, offset=0,
                        strides=(layout.point_step, 4))
    floats[:, :3] = p
    floats[:, 3] = inten
    if has_normals:
        nview = np.ndarray((m, 3), dtype='<f4', buffer=rec, offset=16,
                           strides=(layout.point_step, 4))
        nview[:] = nrm
    rec['ring'] = rings
    return rec


def to_bytes(records: np.ndarray) -> bytes:
    """Return the PointCloud2 ``data`` bytes of packed records (one copy)."""
    return records.tobytes()


def unpack(data: bytes, layout: PointCloudLayout = LAYOUT) -> np.ndarray:
    """Read PointCloud2 ``data`` back into a structured array (zero copy).

    :param data: the message bytes (length a multiple of ``layout.point_step``).
    :param layout: the layout the bytes were packed with.
    :returns: ``(M,)`` read-only structured array.
    :raises PointCloudError: when the length is not a multiple of ``point_step``.
    """
    if len(data) % layout.point_step:
        raise PointCloudError(f'{len(data)} bytes is not a multiple of point_step '
                              f'{layout.point_step}')
    return np.frombuffer(data, dtype=layout.dtype)


#: ``True`` when this machine is big-endian (records are always written little-endian).
HOST_IS_BIGENDIAN = sys.byteorder == 'big'
