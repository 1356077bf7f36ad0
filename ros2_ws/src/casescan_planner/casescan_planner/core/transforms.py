"""Rotation and pose conversions of casescan (the only place they live).

Conventions (see docs/DEVELOPING.md):

* Quaternions are ``(x, y, z, w)`` (ROS, Bullet), unit norm. Functions that *produce*
  quaternions return the canonical sign ``w >= 0`` (``q`` and ``-q`` are the same rotation).
* Rotation matrices are proper orthonormal ``(3, 3)`` arrays that map vectors of the child
  frame into the parent frame: ``v_parent = R @ v_child``; their columns are the child axes
  expressed in the parent frame.
* Roll-pitch-yaw is the ROS/URDF convention: fixed-axis X, then Y, then Z, i.e.
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
* Homogeneous transforms are ``(4, 4)`` arrays ``[[R, p], [0, 0, 0, 1]]``.

Functions that accept a single item also accept a batch with a leading dimension ``N``
where stated; angles are in rad, positions in m.
"""
from __future__ import annotations

import math
from typing import Tuple, Union

import numpy as np

from casescan_planner.errors import TransformError

ArrayLike = Union[np.ndarray, list, tuple, float]

_EPS = 1e-12


def _as_quat(q: ArrayLike) -> np.ndarray:
    """Return ``q`` as a float array of shape ``(4,)`` or ``(N, 4)``.

    :param q: quaternion(s) (x, y, z, w).
    :returns: float64 array.
    :raises TransformError: on a wrong shape, non-finite value or zero norm.
    """
    arr = np.asarray(q, dtype=float)
    if arr.ndim not in (1, 2) or arr.shape[-1] != 4:
        raise TransformError(f'quaternion must have shape (4,) or (N, 4), got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise TransformError('quaternion contains NaN or infinity')
    if np.any(np.linalg.norm(arr, axis=-1) < _EPS):
        raise TransformError('quaternion has zero norm')
    return arr


def _as_matrix(R: ArrayLike) -> np.ndarray:
    """Return ``R`` as a float array of shape ``(3, 3)`` or ``(N, 3, 3)``.

    :param R: rotation matrix or matrices.
    :returns: float64 array.
    :raises TransformError: on a wrong shape or non-finite value.
    """
    arr = np.asarray(R, dtype=float)
    if arr.ndim not in (2, 3) or arr.shape[-2:] != (3, 3):
        raise TransformError(f'rotation matrix must have shape (3, 3) or (N, 3, 3), '
                             f'got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise TransformError('rotation matrix contains NaN or infinity')
    return arr


def normalize_quat(q: ArrayLike) -> np.ndarray:
    """Normalise quaternion(s) to unit norm with the canonical sign ``w >= 0``.

    :param q: quaternion(s) (x, y, z, w), shape ``(4,)`` or ``(N, 4)``.
    :returns: unit quaternion(s), same shape.
    :raises TransformError: on a wrong shape, non-finite value or zero norm.
    """
    arr = _as_quat(q)
    out = arr / np.linalg.norm(arr, axis=-1, keepdims=True)
    sign = np.where(out[..., 3:4] < 0.0, -1.0, 1.0)
    return out * sign


def quat_from_matrix(R: ArrayLike) -> np.ndarray:
    """Convert rotation matrix/matrices to unit quaternion(s) (x, y, z, w), ``w >= 0``.

    Uses Shepperd's method (the largest of the four squared components is taken as the
    pivot), so it is accurate for every rotation including 180 deg ones.

    :param R: rotation matrix ``(3, 3)`` or batch ``(N, 3, 3)``.
    :returns: quaternion ``(4,)`` or ``(N, 4)``.
    :raises TransformError: on a wrong shape or a matrix that is not a rotation
        (not orthonormal within 1e-6 or determinant not +1).
    """
    arr = _as_matrix(R)
    single = arr.ndim == 2
    if single:
        return _quat_from_one_matrix(arr)
    m = arr.reshape(-1, 3, 3)
    eye_err = np.abs(np.einsum('nij,nkj->nik', m, m) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(m)
    if np.any(eye_err > 1e-6) or np.any(np.abs(det - 1.0) > 1e-6):
        raise TransformError('matrix is not a proper rotation (orthonormal, det = +1)')
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    tr = m00 + m11 + m22
    # Four candidate pivots: 4w^2, 4x^2, 4y^2, 4z^2.
    cand = np.stack([1.0 + tr, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22,
                     1.0 - m00 - m11 + m22], axis=1)
    piv = np.argmax(cand, axis=1)
    q = np.empty((m.shape[0], 4))
    s = 2.0 * np.sqrt(np.maximum(cand[np.arange(m.shape[0]), piv], _EPS))
    r21_m_r12 = m[:, 2, 1] - m[:, 1, 2]
    r02_m_r20 = m[:, 0, 2] - m[:, 2, 0]
    r10_m_r01 = m[:, 1, 0] - m[:, 0, 1]
    r10_p_r01 = m[:, 1, 0] + m[:, 0, 1]
    r02_p_r20 = m[:, 0, 2] + m[:, 2, 0]
    r21_p_r12 = m[:, 2, 1] + m[:, 1, 2]
    k = piv == 0
    q[k] = np.stack([r21_m_r12[k] / s[k], r02_m_r20[k] / s[k], r10_m_r01[k] / s[k],
                     0.25 * s[k]], axis=1)
    k = piv == 1
    q[k] = np.stack([0.25 * s[k], r10_p_r01[k] / s[k], r02_p_r20[k] / s[k],
                     r21_m_r12[k] / s[k]], axis=1)
    k = piv == 2
    q[k] = np.stack([r10_p_r01[k] / s[k], 0.25 * s[k], r21_p_r12[k] / s[k],
                     r02_m_r20[k] / s[k]], axis=1)
    k = piv == 3
    q[k] = np.stack([r02_p_r20[k] / s[k], r21_p_r12[k] / s[k], 0.25 * s[k],
                     r10_m_r01[k] / s[k]], axis=1)
    q = normalize_quat(q)
    return q[0] if single else q


def _quat_from_one_matrix(arr: np.ndarray) -> np.ndarray:
    """:func:`quat_from_matrix` of one ``(3, 3)`` matrix in scalar arithmetic.

    The same checks, pivot and operations in the same order as the batch path, so the
    result is the same to the bit; about 30 times faster than the batch path on one matrix
    (no per-call numpy overhead; the simulator converts one tracker pose per frame).

    :param arr: finite float64 ``(3, 3)`` array.
    :returns: quaternion ``(4,)`` (x, y, z, w), ``w >= 0``.
    :raises TransformError: for a matrix that is not a proper rotation.
    """
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = arr.tolist()
    # R R^T - I entry by entry (symmetric: six distinct entries)
    eye_err = max(abs(m00 * m00 + m01 * m01 + m02 * m02 - 1.0),
                  abs(m10 * m10 + m11 * m11 + m12 * m12 - 1.0),
                  abs(m20 * m20 + m21 * m21 + m22 * m22 - 1.0),
                  abs(m00 * m10 + m01 * m11 + m02 * m12),
                  abs(m00 * m20 + m01 * m21 + m02 * m22),
                  abs(m10 * m20 + m11 * m21 + m12 * m22))
    det = (m00 * (m11 * m22 - m12 * m21) - m01 * (m10 * m22 - m12 * m20)
           + m02 * (m10 * m21 - m11 * m20))
    if eye_err > 1e-6 or abs(det - 1.0) > 1e-6:
        raise TransformError('matrix is not a proper rotation (orthonormal, det = +1)')
    tr = m00 + m11 + m22
    cand = (1.0 + tr, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22)
    piv = max(range(4), key=cand.__getitem__)     # the first of equal maxima, as argmax
    s = 2.0 * math.sqrt(max(cand[piv], _EPS))
    if piv == 0:
        q = ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    elif piv == 1:
        q = (0.25 * s, (m10 + m01) / s, (m02 + m20) / s, (m21 - m12) / s)
    elif piv == 2:
        q = ((m10 + m01) / s, 0.25 * s, (m21 + m12) / s, (m02 - m20) / s)
    else:
        q = ((m02 + m20) / s, (m21 + m12) / s, 0.25 * s, (m10 - m01) / s)
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = -1.0 if q[3] / norm < 0.0 else 1.0
    return np.array([v / norm * sign for v in q])


def matrix_from_quat(q: ArrayLike) -> np.ndarray:
    """Convert quaternion(s) (x, y, z, w) to rotation matrix/matrices.

    The quaternion is normalised first (any non-zero norm is accepted).

    :param q: quaternion ``(4,)`` or batch ``(N, 4)``.
    :returns: rotation matrix ``(3, 3)`` or ``(N, 3, 3)``.
    :raises TransformError: on a wrong shape, non-finite value or zero norm.
    """
    arr = _as_quat(q)
    single = arr.ndim == 1
    u = arr.reshape(-1, 4)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    x, y, z, w = u[:, 0], u[:, 1], u[:, 2], u[:, 3]
    out = np.empty((u.shape[0], 3, 3))
    out[:, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[:, 0, 1] = 2.0 * (x * y - z * w)
    out[:, 0, 2] = 2.0 * (x * z + y * w)
    out[:, 1, 0] = 2.0 * (x * y + z * w)
    out[:, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[:, 1, 2] = 2.0 * (y * z - x * w)
    out[:, 2, 0] = 2.0 * (x * z - y * w)
    out[:, 2, 1] = 2.0 * (y * z + x * w)
    out[:, 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return out[0] if single else out


def quat_multiply(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Hamilton product ``a * b`` (rotation ``b`` first, then ``a``).

    ``matrix_from_quat(quat_multiply(a, b)) == matrix_from_quat(a) @ matrix_from_quat(b)``.
    Broadcasts: ``(4,)`` with ``(N, 4)`` gives ``(N, 4)``. The result is not re-signed or
    normalised (the product of unit quaternions is unit).

    :param a: quaternion(s) (x, y, z, w).
    :param b: quaternion(s) (x, y, z, w).
    :returns: product quaternion(s).
    :raises TransformError: on a wrong shape or a zero quaternion.
    """
    qa = _as_quat(a)
    qb = _as_quat(b)
    ax, ay, az, aw = (qa[..., i] for i in range(4))
    bx, by, bz, bw = (qb[..., i] for i in range(4))
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def quat_conjugate(q: ArrayLike) -> np.ndarray:
    """Conjugate (= inverse of a unit quaternion): ``(-x, -y, -z, w)``.

    :param q: quaternion(s) ``(4,)`` or ``(N, 4)``.
    :returns: conjugate(s), same shape.
    :raises TransformError: on a wrong shape or a zero quaternion.
    """
    arr = _as_quat(q).copy()
    arr[..., :3] *= -1.0
    return arr


def rot_x(angle: float) -> np.ndarray:
    """Rotation matrix about the x axis.

    :param angle: rotation angle, rad (right-handed).
    :returns: ``(3, 3)`` rotation matrix.
    """
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """Rotation matrix about the y axis.

    :param angle: rotation angle, rad (right-handed).
    :returns: ``(3, 3)`` rotation matrix.
    """
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """Rotation matrix about the z axis.

    :param angle: rotation angle, rad (right-handed).
    :returns: ``(3, 3)`` rotation matrix.
    """
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def matrix_from_rpy(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> np.ndarray:
    """Rotation matrix of ROS/URDF roll-pitch-yaw: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

    :param roll: rotation about the fixed x axis, rad; scalar or ``(N,)``.
    :param pitch: rotation about the fixed y axis, rad; scalar or ``(N,)``.
    :param yaw: rotation about the fixed z axis, rad; scalar or ``(N,)``.
    :returns: ``(3, 3)`` for scalars, ``(N, 3, 3)`` for arrays.
    :raises TransformError: on non-finite angles or mismatched lengths.
    """
    r, p, y = (np.asarray(v, dtype=float) for v in (roll, pitch, yaw))
    try:
        r, p, y = np.broadcast_arrays(r, p, y)
    except ValueError as exc:
        raise TransformError(f'roll, pitch, yaw shapes do not match: {exc}') from exc
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(p)) and np.all(np.isfinite(y))):
        raise TransformError('roll/pitch/yaw contain NaN or infinity')
    single = r.ndim == 0
    r, p, y = r.reshape(-1), p.reshape(-1), y.reshape(-1)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    out = np.empty((r.size, 3, 3))
    out[:, 0, 0] = cy * cp
    out[:, 0, 1] = cy * sp * sr - sy * cr
    out[:, 0, 2] = cy * sp * cr + sy * sr
    out[:, 1, 0] = sy * cp
    out[:, 1, 1] = sy * sp * sr + cy * cr
    out[:, 1, 2] = sy * sp * cr - cy * sr
    out[:, 2, 0] = -sp
    out[:, 2, 1] = cp * sr
    out[:, 2, 2] = cp * cr
    return out[0] if single else out


def rpy_from_matrix(R: ArrayLike) -> np.ndarray:
    """Roll, pitch, yaw (ROS/URDF fixed-axis XYZ) of rotation matrix/matrices.

    Pitch is in ``[-pi/2, pi/2]``, roll and yaw in ``(-pi, pi]``. At gimbal lock
    (``|pitch| = pi/2``) roll is set to 0 and the whole rotation about z goes to yaw.

    :param R: rotation matrix ``(3, 3)`` or batch ``(N, 3, 3)``.
    :returns: ``(3,)`` array (roll, pitch, yaw) or ``(N, 3)``, rad.
    :raises TransformError: on a wrong shape or non-finite values.
    """
    arr = _as_matrix(R)
    single = arr.ndim == 2
    m = arr.reshape(-1, 3, 3)
    sp = np.clip(-m[:, 2, 0], -1.0, 1.0)
    pitch = np.arcsin(sp)
    cp = np.hypot(m[:, 0, 0], m[:, 1, 0])
    lock = cp < 1e-9
    roll = np.where(lock, 0.0, np.arctan2(m[:, 2, 1], m[:, 2, 2]))
    yaw = np.where(lock, np.arctan2(-m[:, 0, 1], m[:, 1, 1]),
                   np.arctan2(m[:, 1, 0], m[:, 0, 0]))
    out = np.stack([roll, pitch, yaw], axis=1)
    return out[0] if single else out


def pose_matrix(position: ArrayLike, quat: ArrayLike) -> np.ndarray:
    """Homogeneous transform of a pose.

    :param position: translation ``(3,)`` (m) or ``(N, 3)``.
    :param quat: orientation (x, y, z, w) ``(4,)`` or ``(N, 4)``.
    :returns: ``(4, 4)`` or ``(N, 4, 4)`` transform (child -> parent).
    :raises TransformError: on wrong shapes or a zero quaternion.
    """
    p = np.asarray(position, dtype=float)
    if p.ndim not in (1, 2) or p.shape[-1] != 3:
        raise TransformError(f'position must have shape (3,) or (N, 3), got {p.shape}')
    R = matrix_from_quat(quat)
    single = p.ndim == 1 and R.ndim == 2
    p2 = p.reshape(-1, 3)
    R2 = R.reshape(-1, 3, 3)
    n = max(p2.shape[0], R2.shape[0])
    if p2.shape[0] not in (1, n) or R2.shape[0] not in (1, n):
        raise TransformError('position and quaternion batch sizes differ')
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = R2
    T[:, :3, 3] = p2
    T[:, 3, 3] = 1.0
    return T[0] if single else T


def _as_transform(T: ArrayLike) -> np.ndarray:
    """Return ``T`` as a float array ``(4, 4)`` or ``(N, 4, 4)``.

    :param T: homogeneous transform(s).
    :returns: float64 array.
    :raises TransformError: on a wrong shape or non-finite value.
    """
    arr = np.asarray(T, dtype=float)
    if arr.ndim not in (2, 3) or arr.shape[-2:] != (4, 4):
        raise TransformError(f'transform must have shape (4, 4) or (N, 4, 4), got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise TransformError('transform contains NaN or infinity')
    return arr


def pose_from_matrix(T: ArrayLike) -> Tuple[np.ndarray, np.ndarray]:
    """Position and quaternion of homogeneous transform(s).

    :param T: ``(4, 4)`` or ``(N, 4, 4)`` transform.
    :returns: ``(position, quat)``: ``(3,)``/``(N, 3)`` m and ``(4,)``/``(N, 4)`` (x, y, z, w).
    :raises TransformError: on a wrong shape or a non-rotation upper-left block.
    """
    arr = _as_transform(T)
    return arr[..., :3, 3].copy(), quat_from_matrix(arr[..., :3, :3])


def invert_transform(T: ArrayLike) -> np.ndarray:
    """Inverse of rigid homogeneous transform(s): ``[[R^T, -R^T p], [0, 1]]``.

    :param T: ``(4, 4)`` or ``(N, 4, 4)`` rigid transform.
    :returns: inverse, same shape.
    :raises TransformError: on a wrong shape or non-finite values.
    """
    arr = _as_transform(T)
    Rt = np.swapaxes(arr[..., :3, :3], -1, -2)
    out = np.zeros_like(arr)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum('...ij,...j->...i', Rt, arr[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def quat_to_wxyz(q: ArrayLike) -> np.ndarray:
    """Reorder quaternion(s) from ROS (x, y, z, w) to ABB RAPID / scalar-first (w, x, y, z).

    The result is normalised with the canonical sign ``w >= 0`` (RAPID requires unit
    quaternions in robtargets and tooldata).

    :param q: quaternion(s) (x, y, z, w), ``(4,)`` or ``(N, 4)``.
    :returns: (q1, q2, q3, q4) = (w, x, y, z), same shape.
    :raises TransformError: on a wrong shape or a zero quaternion.
    """
    u = normalize_quat(q)
    return np.concatenate([u[..., 3:4], u[..., :3]], axis=-1)


def quat_from_wxyz(q: ArrayLike) -> np.ndarray:
    """Reorder quaternion(s) from scalar-first (w, x, y, z) to ROS (x, y, z, w).

    :param q: quaternion(s) (w, x, y, z), ``(4,)`` or ``(N, 4)``.
    :returns: unit quaternion(s) (x, y, z, w), ``w >= 0``, same shape.
    :raises TransformError: on a wrong shape or a zero quaternion.
    """
    arr = _as_quat(q)
    return normalize_quat(np.concatenate([arr[..., 1:4], arr[..., 0:1]], axis=-1))


def quat_from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> np.ndarray:
    """Quaternion (x, y, z, w) of a rotation by ``angle`` about ``axis``.

    :param axis: rotation axis ``(3,)`` or ``(N, 3)`` (normalised here, must be non-zero).
    :param angle: rotation angle, rad, scalar or ``(N,)``.
    :returns: unit quaternion ``(4,)`` or ``(N, 4)`` (sign not canonicalised, so
        ``angle`` in ``(pi, 2 pi)`` gives ``w < 0``).
    :raises TransformError: on a zero axis or non-finite values.
    """
    a = np.asarray(axis, dtype=float)
    if a.ndim not in (1, 2) or a.shape[-1] != 3:
        raise TransformError(f'axis must have shape (3,) or (N, 3), got {a.shape}')
    ang = np.asarray(angle, dtype=float)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(ang))):
        raise TransformError('axis/angle contain NaN or infinity')
    nrm = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(nrm < _EPS):
        raise TransformError('rotation axis has zero length')
    u = a / nrm
    half = 0.5 * ang[..., None]
    return np.concatenate([u * np.sin(half), np.cos(half)], axis=-1)


def axis_angle_from_quat(q: ArrayLike) -> Tuple[np.ndarray, np.ndarray]:
    """Axis and angle of quaternion(s) (x, y, z, w).

    :param q: quaternion(s) ``(4,)`` or ``(N, 4)``.
    :returns: ``(axis, angle)``: unit axis ``(3,)``/``(N, 3)`` and angle in ``[0, pi]`` rad
        (axis (1, 0, 0) for the identity).
    :raises TransformError: on a wrong shape or a zero quaternion.
    """
    u = normalize_quat(q)
    s = np.linalg.norm(u[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(s, u[..., 3])
    safe = np.where(s[..., None] > _EPS, u[..., :3] / np.maximum(s[..., None], _EPS),
                    np.array([1.0, 0.0, 0.0]))
    return safe, angle


def quat_angle_between(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Angle of the rotation taking orientation ``a`` to orientation ``b``.

    :param a: quaternion(s) (x, y, z, w).
    :param b: quaternion(s) (x, y, z, w).
    :returns: angle(s) in ``[0, pi]`` rad.
    :raises TransformError: on a wrong shape or a zero quaternion.
    """
    ua = _as_quat(a) / np.linalg.norm(_as_quat(a), axis=-1, keepdims=True)
    ub = _as_quat(b) / np.linalg.norm(_as_quat(b), axis=-1, keepdims=True)
    rel = quat_multiply(quat_conjugate(ua), ub)
    # atan2 form: accurate also for tiny angles (arccos of ~1 loses half the digits).
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), np.abs(rel[..., 3]))


def quat_slerp(a: ArrayLike, b: ArrayLike, s: ArrayLike) -> np.ndarray:
    """Spherical linear interpolation between two orientations, shortest arc.

    :param a: start quaternion (x, y, z, w), ``(4,)``.
    :param b: end quaternion, ``(4,)``.
    :param s: path parameters in [0, 1], ``(K,)`` (or a scalar).
    :returns: ``(K, 4)`` unit quaternions (``(4,)`` for a scalar ``s``).
    :raises TransformError: on a wrong shape or a zero quaternion.
    """
    qa = normalize_quat(a)
    qb = normalize_quat(b)
    if qa.shape != (4,) or qb.shape != (4,):
        raise TransformError(f'quat_slerp needs two (4,) quaternions, got {qa.shape}, '
                             f'{qb.shape}')
    d = float(np.dot(qa, qb))
    if d < 0.0:
        qb, d = -qb, -d
    ss = np.asarray(s, dtype=float)
    t = np.atleast_1d(ss)[:, None]
    if d > 1.0 - 1e-12:
        out = qa + t * (qb - qa)
    else:
        theta = math.acos(min(1.0, d))
        out = (np.sin((1.0 - t) * theta) * qa + np.sin(t * theta) * qb) / math.sin(theta)
    out = out / np.linalg.norm(out, axis=1, keepdims=True)
    return out[0] if ss.ndim == 0 else out
