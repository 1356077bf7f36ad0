"""Unit tests of casescan_planner.core.transforms."""
import numpy as np
import pytest

from casescan_planner.core import transforms as tf
from casescan_planner.errors import PlannerError, TransformError


def _random_quats(n: int, seed: int = 1) -> np.ndarray:
    """Return ``n`` random unit quaternions (x, y, z, w), uniform on SO(3)."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _same_rotation(a: np.ndarray, b: np.ndarray) -> bool:
    """Return whether quaternions ``a`` and ``b`` are the same rotation (q ~ -q)."""
    return bool(np.all(np.abs(np.abs(np.sum(a * b, axis=-1)) - 1.0) < 1e-10))


def test_identity_known_values():
    assert np.allclose(tf.matrix_from_quat([0, 0, 0, 1]), np.eye(3))
    assert np.allclose(tf.quat_from_matrix(np.eye(3)), [0, 0, 0, 1])


@pytest.mark.parametrize('axis,fn', [(0, tf.rot_x), (1, tf.rot_y), (2, tf.rot_z)])
def test_rot_axes_known_values(axis, fn):
    angle = 0.7
    q = tf.quat_from_matrix(fn(angle))
    expected = np.zeros(4)
    expected[axis] = np.sin(angle / 2)
    expected[3] = np.cos(angle / 2)
    assert np.allclose(q, expected)
    # Right-handed: rot_z(90 deg) maps x to y.
    assert np.allclose(tf.rot_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(tf.rot_x(np.pi / 2) @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(tf.rot_y(np.pi / 2) @ [0, 0, 1], [1, 0, 0])


def test_half_turns_are_exact():
    for fn, axis in ((tf.rot_x, 0), (tf.rot_y, 1), (tf.rot_z, 2)):
        q = tf.quat_from_matrix(fn(np.pi))
        expected = np.zeros(4)
        expected[axis] = 1.0
        assert np.allclose(q, expected, atol=1e-12)
    # A 180 deg turn about a diagonal axis.
    q = tf.quat_from_axis_angle([1, 1, 0], np.pi)
    assert _same_rotation(tf.quat_from_matrix(tf.matrix_from_quat(q)), q)


def test_round_trip_batch_and_single():
    q = _random_quats(500)
    R = tf.matrix_from_quat(q)
    assert R.shape == (500, 3, 3)
    assert np.allclose(np.einsum('nij,nkj->nik', R, R), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    q2 = tf.quat_from_matrix(R)
    assert q2.shape == (500, 4)
    assert _same_rotation(q, q2)
    assert np.all(q2[:, 3] >= 0.0)
    assert np.allclose(np.linalg.norm(q2, axis=1), 1.0)
    single = tf.quat_from_matrix(R[3])
    assert single.shape == (4,)
    assert np.allclose(single, q2[3])
    assert tf.matrix_from_quat(q[3]).shape == (3, 3)


def test_single_matrix_path_equals_the_batch_path_to_the_bit():
    # one (3, 3) matrix goes through a scalar path; the batch (numpy) path is its oracle:
    # every pivot (random rotations, half turns about each axis and a diagonal), the sign
    # rule, and matrices at and beyond the 1e-6 rotation tolerance
    R = list(tf.matrix_from_quat(_random_quats(2000, seed=7)))
    R += [tf.rot_x(np.pi), tf.rot_y(np.pi), tf.rot_z(np.pi), np.eye(3),
          tf.matrix_from_quat(tf.quat_from_axis_angle([1, 1, 0], np.pi)),
          tf.matrix_from_quat(tf.quat_from_axis_angle([0, 1, 1], np.pi - 1e-9))]
    batch = tf.quat_from_matrix(np.array(R))
    single = np.array([tf.quat_from_matrix(r) for r in R])
    assert np.array_equal(single, batch)
    pivots = {int(np.argmax(np.abs(q))) for q in batch}
    assert pivots == {0, 1, 2, 3}
    skewed = np.eye(3)
    for eps, ok in ((2.5e-7, True), (2e-6, False)):   # R R^T - I: 5e-7, 4e-6
        skewed[0, 0] = 1.0 + eps
        for arg in (skewed, skewed[None]):
            if ok:
                tf.quat_from_matrix(arg)
            else:
                with pytest.raises(TransformError, match='proper rotation'):
                    tf.quat_from_matrix(arg)
    reflection = np.diag([1.0, 1.0, -1.0])
    for arg in (reflection, reflection[None]):
        with pytest.raises(TransformError, match='proper rotation'):
            tf.quat_from_matrix(arg)


def test_matrix_from_quat_normalises():
    q = np.array([0.0, 0.0, np.sin(0.3), np.cos(0.3)])
    assert np.allclose(tf.matrix_from_quat(5.0 * q), tf.rot_z(0.6))
    assert np.allclose(tf.matrix_from_quat(-q), tf.rot_z(0.6))


def test_quat_multiply_matches_matrix_product():
    a, b = _random_quats(200, 2), _random_quats(200, 3)
    ab = tf.quat_multiply(a, b)
    assert np.allclose(tf.matrix_from_quat(ab),
                       tf.matrix_from_quat(a) @ tf.matrix_from_quat(b))
    # Broadcast single with batch.
    ab0 = tf.quat_multiply(a[0], b)
    assert ab0.shape == (200, 4)
    assert np.allclose(tf.matrix_from_quat(ab0), tf.matrix_from_quat(a[0]) @
                       tf.matrix_from_quat(b))


def test_conjugate_is_inverse():
    q = _random_quats(50, 4)
    prod = tf.quat_multiply(q, tf.quat_conjugate(q))
    assert np.allclose(tf.normalize_quat(prod), np.tile([0, 0, 0, 1.0], (50, 1)))
    assert np.allclose(tf.quat_conjugate([1, 2, 3, 4]), [-1, -2, -3, 4])


def test_rpy_known_values_urdf_convention():
    # tool0 of the ABB robot: flange rotated rpy(0, 90 deg, 0): tool z = flange x.
    R = tf.matrix_from_rpy(0.0, np.pi / 2, 0.0)
    assert np.allclose(R @ [0, 0, 1], [1, 0, 0])
    # Fixed-axis XYZ: R = Rz(yaw) Ry(pitch) Rx(roll).
    r, p, y = 0.3, -0.4, 1.2
    assert np.allclose(tf.matrix_from_rpy(r, p, y), tf.rot_z(y) @ tf.rot_y(p) @ tf.rot_x(r))


def test_rpy_round_trip_batch():
    rng = np.random.default_rng(5)
    n = 300
    rpy = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.5, 1.5, n),
                           rng.uniform(-np.pi, np.pi, n)])
    R = tf.matrix_from_rpy(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    assert R.shape == (n, 3, 3)
    back = tf.rpy_from_matrix(R)
    assert back.shape == (n, 3)
    assert np.allclose(back, rpy)
    assert tf.rpy_from_matrix(R[0]).shape == (3,)


def test_rpy_gimbal_lock_reproduces_rotation():
    R = tf.matrix_from_rpy(0.4, np.pi / 2, 0.9)
    r, p, y = tf.rpy_from_matrix(R)
    assert np.isclose(p, np.pi / 2)
    assert np.allclose(tf.matrix_from_rpy(r, p, y), R, atol=1e-9)


def test_pose_matrix_and_inverse():
    q = _random_quats(20, 6)
    p = np.random.default_rng(7).normal(size=(20, 3))
    T = tf.pose_matrix(p, q)
    assert T.shape == (20, 4, 4)
    Ti = tf.invert_transform(T)
    assert np.allclose(T @ Ti, np.eye(4), atol=1e-12)
    p2, q2 = tf.pose_from_matrix(T)
    assert np.allclose(p2, p)
    assert _same_rotation(q2, q)
    T0 = tf.pose_matrix(p[0], q[0])
    assert T0.shape == (4, 4)
    assert np.allclose(T0 @ np.append([1.0, 0, 0], 1.0),
                       np.append(tf.matrix_from_quat(q[0]) @ [1.0, 0, 0] + p[0], 1.0))
    pos, quat = tf.pose_from_matrix(T0)
    assert pos.shape == (3,) and quat.shape == (4,)


def test_wxyz_order_for_rapid():
    q = np.array([0.1, 0.2, 0.3, -0.9])
    wxyz = tf.quat_to_wxyz(q)
    n = q / np.linalg.norm(q)
    assert np.allclose(wxyz, -np.array([n[3], n[0], n[1], n[2]]))
    assert wxyz[0] > 0
    assert np.allclose(tf.quat_from_wxyz(wxyz), -n)
    batch = tf.quat_to_wxyz(_random_quats(10))
    assert batch.shape == (10, 4) and np.all(batch[:, 0] >= 0)


def test_axis_angle_round_trip():
    q = tf.quat_from_axis_angle([0, 0, 2.0], 0.5)
    axis, angle = tf.axis_angle_from_quat(q)
    assert np.allclose(axis, [0, 0, 1]) and np.isclose(angle, 0.5)
    assert np.isclose(tf.quat_angle_between(q, [0, 0, 0, 1]), 0.5)


@pytest.mark.parametrize('call', [
    lambda: tf.matrix_from_quat([0, 0, 0, 0]),
    lambda: tf.matrix_from_quat([0, 0, 1]),
    lambda: tf.matrix_from_quat([np.nan, 0, 0, 1]),
    lambda: tf.quat_from_matrix(np.ones((3, 3))),
    lambda: tf.quat_from_matrix(-np.eye(3)),
    lambda: tf.quat_from_matrix(np.eye(4)),
    lambda: tf.pose_matrix([0, 0], [0, 0, 0, 1]),
    lambda: tf.invert_transform(np.eye(3)),
    lambda: tf.quat_from_axis_angle([0, 0, 0], 1.0),
    lambda: tf.matrix_from_rpy([0, 1], [0, 1, 2], 0.0),
])
def test_bad_input_raises(call):
    with pytest.raises(TransformError):
        call()
    assert issubclass(TransformError, PlannerError)
