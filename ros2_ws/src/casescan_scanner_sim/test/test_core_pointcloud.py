"""Tests of the ROS-free PointCloud2 packing (casescan_scanner_sim.core.pointcloud)."""
import numpy as np
import pytest

from casescan_scanner_sim.core.pointcloud import (FLOAT32, LAYOUT, LAYOUT_WITH_NORMALS,
                                                  UINT16, make_layout, pack, to_bytes,
                                                  unpack)
from casescan_scanner_sim.errors import PointCloudError


def frame(m, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 1, (m, 3)).astype(np.float32)
    inten = rng.uniform(0, 2, m).astype(np.float32)
    ring = rng.integers(0, 14, m).astype(np.uint16)
    nrm = rng.normal(size=(m, 3)).astype(np.float32)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    return pts, inten, ring, nrm


def test_layout_follows_pointfield_conventions():
    assert (FLOAT32, UINT16) == (7, 4)             # sensor_msgs/PointField constants
    assert LAYOUT.names == ('x', 'y', 'z', 'intensity', 'ring')
    assert [f.offset for f in LAYOUT.fields] == [0, 4, 8, 12, 16]
    assert [f.datatype for f in LAYOUT.fields] == [7, 7, 7, 7, 4]
    assert all(f.count == 1 for f in LAYOUT.fields)
    assert LAYOUT.point_step == 20 and LAYOUT.dtype.itemsize == 20
    assert not LAYOUT.is_bigendian
    assert LAYOUT_WITH_NORMALS.names == ('x', 'y', 'z', 'intensity', 'normal_x', 'normal_y',
                                         'normal_z', 'ring')
    assert [f.offset for f in LAYOUT_WITH_NORMALS.fields] == [0, 4, 8, 12, 16, 20, 24, 28]
    assert LAYOUT_WITH_NORMALS.point_step == 32
    assert LAYOUT.row_step(8000) == 160000
    # fields never overlap and fit the record
    for lay in (LAYOUT, LAYOUT_WITH_NORMALS):
        ends = [f.offset + (4 if f.datatype == FLOAT32 else 2) for f in lay.fields]
        assert all(e <= o for e, o in zip(ends[:-1], [f.offset for f in lay.fields][1:]))
        assert ends[-1] <= lay.point_step


def test_round_trip_and_size():
    pts, inten, ring, _ = frame(8000)
    data = to_bytes(pack(pts, inten, ring))
    assert isinstance(data, bytes)
    assert len(data) == LAYOUT.point_step * 8000
    back = unpack(data)
    assert np.array_equal(np.stack([back['x'], back['y'], back['z']], axis=1), pts)
    assert np.array_equal(back['intensity'], inten)
    assert np.array_equal(back['ring'], ring)
    # byte-level: point 5's y at offset 5 * 20 + 4, little-endian float32
    assert np.frombuffer(data, '<f4', count=1, offset=5 * 20 + 4)[0] == pts[5, 1]
    assert np.frombuffer(data, '<u2', count=1, offset=7 * 20 + 16)[0] == ring[7]
    # padding is zero, so identical frames give identical bytes
    assert np.all(np.frombuffer(data, np.uint8).reshape(8000, 20)[:, 18:] == 0)


def test_round_trip_with_normals_and_float64_input():
    pts, inten, ring, nrm = frame(1000, seed=1)
    rec = pack(pts.astype(np.float64), inten.astype(np.float64), ring.astype(np.int64), nrm)
    assert rec.dtype == LAYOUT_WITH_NORMALS.dtype and rec.nbytes == 32 * 1000
    back = unpack(rec.tobytes(), LAYOUT_WITH_NORMALS)
    got = np.stack([back['normal_x'], back['normal_y'], back['normal_z']], axis=1)
    assert np.array_equal(got, nrm)
    assert np.array_equal(back['z'], pts[:, 2])


def test_reused_buffer_and_empty_frame():
    buf = np.zeros(100, dtype=LAYOUT.dtype)
    pts, inten, ring, _ = frame(60, seed=2)
    rec = pack(pts, inten, ring, out=buf)
    assert rec.base is buf or np.shares_memory(rec, buf)
    assert np.array_equal(buf['x'][:60], pts[:, 0])
    empty = pack(np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.uint16))
    assert to_bytes(empty) == b''


def test_bad_shapes_raise():
    pts, inten, ring, nrm = frame(10)
    with pytest.raises(PointCloudError):
        pack(pts[:, :2], inten, ring)
    with pytest.raises(PointCloudError):
        pack(pts, inten[:5], ring)
    with pytest.raises(PointCloudError):
        pack(pts, inten, ring, layout=make_layout(True))
    with pytest.raises(PointCloudError):
        pack(pts, inten, ring, out=np.zeros(5, dtype=LAYOUT.dtype))
    with pytest.raises(PointCloudError):
        unpack(b'\x00' * 21)
