"""Closed-form kinematics of ortho-parallel-wrist robots (IRB 6700), vectorised, ROS-free.

The inverse kinematics follows the geometry published by Brandstoetter, Angerer and Hofbaur
(2014): the wrist centre ``C = p - c4 * z_tool`` fixes joints 1-3 through the triangle
shoulder-elbow-wrist (two shoulder sides x two elbow configurations), and joints 4-6 are
the z-y-z Euler angles of the wrist rotation ``R_c^T R`` (two wrist configurations), so up
to 8 solutions. Joints with a range above 360 deg (j4 +/-300, j6 +/-360 on the IRB 6700)
have further equivalent values ``q +/- 2 pi``; :meth:`OPWKinematics.inverse` lists them.

Poses are ``tool0`` in ``base_link`` as homogeneous ``(4, 4)`` transforms (m); joint values
are URDF joint positions in rad. Everything works on batches: ``(N, 4, 4)`` poses and
``(N, 6)`` joints.

Branch index of a solution (0..7): ``2 * arm + wrist`` with ``arm`` 0 = front shoulder,
elbow up; 1 = front, elbow down; 2 = back shoulder (joint 1 turned by 180 deg), elbow
``theta3 = +delta``; 3 = back, ``theta3 = -delta``; ``wrist`` 0 = ``theta5 >= 0``,
1 = flipped wrist (``theta4 + pi, -theta5, theta6 + pi``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import numpy as np

from casescan_scanner_sim.core.robot_model import (IRB6700_LIMITS, IRB6700_OPW,
                                                   IRB6700_SPEED_LIMITS, OPWParameters)
from casescan_scanner_sim.errors import KinematicsError

#: Reason strings of :class:`IKResult` (and of the reachability report).
REASON_OK = 'ok'
REASON_OUT_OF_REACH = 'out of reach'
REASON_JOINT_LIMIT = 'joint limit'
REASON_WRIST_SINGULARITY = 'wrist singularity'

#: Default threshold on ``|sin q5|`` below which a solution counts as wrist-singular
#: (about 2 deg of joint 5).
DEFAULT_SINGULARITY_THRESHOLD = math.sin(math.radians(2.0))
#: Tolerance on joint limits, rad (solutions this far outside still count as inside and are
#: clipped onto the limit).
LIMIT_TOLERANCE = 1e-9
_TWO_PI = 2.0 * math.pi


def wrap_to_pi(a: np.ndarray) -> np.ndarray:
    """Wrap angles into ``(-pi, pi]``.

    :param a: angles, rad, any shape.
    :returns: wrapped angles, same shape.
    """
    w = np.remainder(np.asarray(a, dtype=float) + math.pi, _TWO_PI) - math.pi
    return np.where(w == -math.pi, math.pi, w)


@dataclass
class IKResult:
    """Result of :meth:`OPWKinematics.inverse_nearest`.

    :param q: the chosen joint values, rad, ``(6,)``, or ``None`` when no valid solution.
    :param reason: ``'ok'``, ``'out of reach'``, ``'joint limit'`` or
        ``'wrist singularity'``.
    :param solutions: all solutions inside the joint limits, rad, ``(K, 6)`` (wrap variants
        included; near-singular ones included).
    :param branch: branch index (0..7) of ``q``, -1 when ``q`` is ``None``.
    """

    q: Optional[np.ndarray]
    reason: str
    solutions: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    branch: int = -1


def _as_poses(T: np.ndarray) -> Tuple[np.ndarray, bool]:
    arr = np.asarray(T, dtype=float)
    single = arr.ndim == 2
    if single:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise KinematicsError(f'poses must have shape (4, 4) or (N, 4, 4), got '
                              f'{np.shape(T)}')
    if not np.all(np.isfinite(arr)):
        raise KinematicsError('poses contain non-finite values')
    return arr, single


def _as_joints(q: np.ndarray) -> Tuple[np.ndarray, bool]:
    arr = np.asarray(q, dtype=float)
    single = arr.ndim == 1
    if single:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise KinematicsError(f'joint values must have shape (6,) or (N, 6), got '
                              f'{np.shape(q)}')
    if not np.all(np.isfinite(arr)):
        raise KinematicsError('joint values contain non-finite values')
    return arr, single


class OPWKinematics:
    """Forward and closed-form inverse kinematics of an OPW robot (default: IRB 6700).

    :param params: OPW geometry with the joint sign/offset convention of the URDF.
    :param limits: joint limits, rad, ``(6, 2)``.
    :param speed_limits: joint speed limits, rad/s, ``(6,)`` (used for the default weights).
    :param singularity_threshold: ``|sin q5|`` below this counts as wrist singularity.
    :param weights: weights of the joint distance used to pick the nearest solution,
        ``(6,)``; default: the slowest joint speed over each joint's speed (a distance in
        units of the time the joint needs, so the fast wrist joints weigh less).
    :raises KinematicsError: on malformed limits or weights.
    """

    def __init__(self, params: OPWParameters = IRB6700_OPW,
                 limits: np.ndarray = IRB6700_LIMITS,
                 speed_limits: np.ndarray = IRB6700_SPEED_LIMITS,
                 singularity_threshold: float = DEFAULT_SINGULARITY_THRESHOLD,
                 weights: Optional[Sequence[float]] = None) -> None:
        """Store the geometry and precompute constants."""
        self.params = params
        self.limits = np.array(limits, dtype=float)
        if self.limits.shape != (6, 2) or np.any(self.limits[:, 0] >= self.limits[:, 1]):
            raise KinematicsError(f'limits must be (6, 2) with lower < upper, got '
                                  f'{self.limits}')
        self.speed_limits = np.array(speed_limits, dtype=float)
        if self.speed_limits.shape != (6,) or np.any(self.speed_limits <= 0.0):
            raise KinematicsError('speed_limits must be 6 positive values, rad/s')
        if not 0.0 <= singularity_threshold < 1.0:
            raise KinematicsError('singularity_threshold must be in [0, 1)')
        self.singularity_threshold = float(singularity_threshold)
        if weights is None:
            w = self.speed_limits.min() / self.speed_limits
        else:
            w = np.asarray(weights, dtype=float)
            if w.shape != (6,) or np.any(w < 0.0) or not np.any(w > 0.0):
                raise KinematicsError('weights must be 6 non-negative values, not all zero')
        self.weights = w
        self._signs = np.asarray(params.signs, dtype=float)
        self._offsets = np.asarray(params.offsets, dtype=float)
        # Wrap multiples k (q + 2 pi k) that can lie within the limits, per joint.
        span = self.limits[:, 1] - self.limits[:, 0]
        self._max_wrap = np.floor(span / _TWO_PI + 1e-12).astype(int)

    # ------------------------------------------------------------------ conventions
    def theta_from_q(self, q: np.ndarray) -> np.ndarray:
        """OPW angles from URDF joint values: ``theta = sign * q + offset``.

        :param q: joint values, rad, ``(..., 6)``.
        :returns: OPW angles, rad, same shape.
        """
        return self._signs * np.asarray(q, dtype=float) + self._offsets

    def q_from_theta(self, theta: np.ndarray) -> np.ndarray:
        """URDF joint values from OPW angles (inverse of :meth:`theta_from_q`).

        :param theta: OPW angles, rad, ``(..., 6)``.
        :returns: joint values, rad, same shape (not wrapped).
        """
        return self._signs * (np.asarray(theta, dtype=float) - self._offsets)

    # ------------------------------------------------------------------------ FK
    def forward(self, q: np.ndarray) -> np.ndarray:
        """Pose of ``tool0`` in ``base_link``.

        :param q: joint values, rad, ``(6,)`` or ``(N, 6)``.
        :returns: ``(4, 4)`` or ``(N, 4, 4)`` transform(s), m.
        :raises KinematicsError: on a wrong shape or non-finite values.
        """
        qa, single = _as_joints(q)
        p = self.params
        th = self.theta_from_q(qa)
        c = np.cos(th)
        s = np.sin(th)
        t23 = th[:, 1] + th[:, 2]
        c23, s23 = np.cos(t23), np.sin(t23)
        c1, s1 = c[:, 0], s[:, 0]
        # Wrist centre in the arm plane frame (x radial, y lateral, z up), then about z.
        rx = p.a1 + p.c2 * s[:, 1] + p.a2 * c23 + p.c3 * s23
        rz = p.c1 + p.c2 * c[:, 1] - p.a2 * s23 + p.c3 * c23
        cx = c1 * rx - s1 * p.b
        cy = s1 * rx + c1 * p.b
        n = qa.shape[0]
        # R0c = Rz(t1) Ry(t23)
        R0c = np.empty((n, 3, 3))
        R0c[:, 0, 0] = c1 * c23
        R0c[:, 0, 1] = -s1
        R0c[:, 0, 2] = c1 * s23
        R0c[:, 1, 0] = s1 * c23
        R0c[:, 1, 1] = c1
        R0c[:, 1, 2] = s1 * s23
        R0c[:, 2, 0] = -s23
        R0c[:, 2, 1] = 0.0
        R0c[:, 2, 2] = c23
        # Rce = Rz(t4) Ry(t5) Rz(t6)
        c4, s4, c5, s5, c6, s6 = c[:, 3], s[:, 3], c[:, 4], s[:, 4], c[:, 5], s[:, 5]
        Rce = np.empty((n, 3, 3))
        Rce[:, 0, 0] = c4 * c5 * c6 - s4 * s6
        Rce[:, 0, 1] = -c4 * c5 * s6 - s4 * c6
        Rce[:, 0, 2] = c4 * s5
        Rce[:, 1, 0] = s4 * c5 * c6 + c4 * s6
        Rce[:, 1, 1] = -s4 * c5 * s6 + c4 * c6
        Rce[:, 1, 2] = s4 * s5
        Rce[:, 2, 0] = -s5 * c6
        Rce[:, 2, 1] = s5 * s6
        Rce[:, 2, 2] = c5
        R = R0c @ Rce
        T = np.zeros((n, 4, 4))
        T[:, :3, :3] = R
        T[:, 0, 3] = cx + p.c4 * R[:, 0, 2]
        T[:, 1, 3] = cy + p.c4 * R[:, 1, 2]
        T[:, 2, 3] = rz + p.c4 * R[:, 2, 2]
        T[:, 3, 3] = 1.0
        return T[0] if single else T

    # ------------------------------------------------------------------------ IK
    def solve_branches(self, T: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """All 8 closed-form solutions per pose, before joint limits.

        :param T: ``tool0`` pose(s) in ``base_link``, ``(4, 4)`` or ``(N, 4, 4)``.
        :returns: ``(q, reachable)``: joint values ``(N, 8, 6)`` rad with every angle wrapped
            into ``(-pi, pi]`` (NaN where the arm cannot reach), and ``(N, 8)`` bool. A single
            pose gives ``N = 1``.
        :raises KinematicsError: on a wrong shape or non-finite values.
        """
        Ta, _ = _as_poses(T)
        p = self.params
        n = Ta.shape[0]
        R = Ta[:, :3, :3]
        C = Ta[:, :3, 3] - p.c4 * R[:, :, 2]
        cx, cy, cz = C[:, 0], C[:, 1], C[:, 2]
        rho2 = cx * cx + cy * cy - p.b * p.b
        lateral_ok = rho2 >= 0.0
        nx1 = np.sqrt(np.maximum(rho2, 0.0)) - p.a1
        dz = cz - p.c1
        k2 = p.a2 * p.a2 + p.c3 * p.c3
        k = math.sqrt(k2)
        phi = np.arctan2(cy, cx)
        psi_b = np.arctan2(p.b, nx1 + p.a1)
        theta1 = np.stack([phi - psi_b, phi + psi_b - math.pi], axis=1)       # (n, 2)
        horiz = np.stack([nx1, nx1 + 2.0 * p.a1], axis=1)                      # (n, 2)
        s_sq = horiz ** 2 + dz[:, None] ** 2
        s_len = np.sqrt(s_sq)
        with np.errstate(divide='ignore', invalid='ignore'):
            cos_alpha = (s_sq + p.c2 ** 2 - k2) / (2.0 * s_len * p.c2)
            cos_delta = (s_sq - p.c2 ** 2 - k2) / (2.0 * p.c2 * k)
        tol = 1e-12
        reach = (np.abs(cos_alpha) <= 1.0 + tol) & (np.abs(cos_delta) <= 1.0 + tol) & \
            (s_len > 0.0) & lateral_ok[:, None]
        alpha = np.arccos(np.clip(cos_alpha, -1.0, 1.0))
        delta = np.arccos(np.clip(cos_delta, -1.0, 1.0))
        psi = np.stack([np.arctan2(nx1, dz), -np.arctan2(nx1 + 2.0 * p.a1, dz)], axis=1)
        beta3 = math.atan2(p.a2, p.c3)
        # Arm solutions (n, 4): front (i, ii), back (iii, iv).
        t1 = np.repeat(theta1, 2, axis=1)
        t2 = np.stack([psi[:, 0] - alpha[:, 0], psi[:, 0] + alpha[:, 0],
                       psi[:, 1] - alpha[:, 1], psi[:, 1] + alpha[:, 1]], axis=1)
        t3 = np.stack([delta[:, 0] - beta3, -delta[:, 0] - beta3,
                       delta[:, 1] - beta3, -delta[:, 1] - beta3], axis=1)
        arm_ok = np.repeat(reach, 2, axis=1)
        # Wrist: Rce = R0c^T R for each arm solution.
        c1, s1 = np.cos(t1), np.sin(t1)
        t23 = t2 + t3
        c23, s23 = np.cos(t23), np.sin(t23)
        # Columns of R0c: x = (c1 c23, s1 c23, -s23), y = (-s1, c1, 0), z = (c1 s23, s1 s23, c23)
        ex = np.stack([c1 * c23, s1 * c23, -s23], axis=-1)       # (n, 4, 3)
        ey = np.stack([-s1, c1, np.zeros_like(c1)], axis=-1)
        ez = np.stack([c1 * s23, s1 * s23, c23], axis=-1)
        Rz = R[:, :, 2]                                          # (n, 3) tool z
        Rx = R[:, :, 0]
        Ry = R[:, :, 1]
        r02 = np.einsum('nak,nk->na', ex, Rz)
        r12 = np.einsum('nak,nk->na', ey, Rz)
        r22 = np.einsum('nak,nk->na', ez, Rz)
        r20 = np.einsum('nak,nk->na', ez, Rx)
        r21 = np.einsum('nak,nk->na', ez, Ry)
        t5 = np.arctan2(np.hypot(r02, r12), r22)
        t4 = np.arctan2(r12, r02)
        t6 = np.arctan2(r21, -r20)
        theta = np.empty((n, 8, 6))
        for w in range(2):
            sl = slice(w, 8, 2)
            theta[:, sl, 0] = t1
            theta[:, sl, 1] = t2
            theta[:, sl, 2] = t3
            if w == 0:
                theta[:, sl, 3] = t4
                theta[:, sl, 4] = t5
                theta[:, sl, 5] = t6
            else:
                theta[:, sl, 3] = t4 + math.pi
                theta[:, sl, 4] = -t5
                theta[:, sl, 5] = t6 + math.pi
        q = wrap_to_pi(self.q_from_theta(theta))
        ok = np.repeat(arm_ok, 2, axis=1)
        q[~ok] = np.nan
        return q, ok

    def _in_limits(self, q: np.ndarray) -> np.ndarray:
        lo = self.limits[:, 0] - LIMIT_TOLERANCE
        hi = self.limits[:, 1] + LIMIT_TOLERANCE
        with np.errstate(invalid='ignore'):
            return np.all((q >= lo) & (q <= hi), axis=-1)

    def _nearest_wrap(self, q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
        """Shift each joint by multiples of 2 pi toward ``q_ref`` while staying in limits.

        :param q: joint values ``(..., 6)`` rad (canonical, within (-pi, pi]).
        :param q_ref: reference ``(..., 6)`` broadcastable to ``q``.
        :returns: shifted values (joints without wrap room unchanged).
        """
        out = np.array(q, dtype=float, copy=True)
        lo = self.limits[:, 0] - LIMIT_TOLERANCE
        hi = self.limits[:, 1] + LIMIT_TOLERANCE
        ref = np.broadcast_to(q_ref, out.shape)
        for j in np.nonzero(self._max_wrap >= 1)[0]:
            base = out[..., j]
            cand = base + _TWO_PI * np.round((ref[..., j] - base) / _TWO_PI)
            # Bring the candidate back into the limits if the nearest multiple left them.
            cand = np.where(cand > hi[j], cand - _TWO_PI, cand)
            cand = np.where(cand < lo[j], cand + _TWO_PI, cand)
            ok = (cand >= lo[j]) & (cand <= hi[j])
            out[..., j] = np.where(ok, cand, base)
        return out

    def _canonical_in_limits(self, q: np.ndarray) -> np.ndarray:
        """Move wrapped joints into the limits when the canonical value lies outside.

        :param q: ``(..., 6)`` rad.
        :returns: same shape; joints that cannot be brought inside stay as they were.
        """
        return self._nearest_wrap(q, np.zeros(6))

    def inverse(self, T: np.ndarray, include_wraps: bool = True) -> np.ndarray:
        """All inverse-kinematics solutions of one pose inside the joint limits.

        :param T: ``tool0`` pose in ``base_link``, ``(4, 4)``, m.
        :param include_wraps: also list the ``q +/- 2 pi`` variants of joints whose range
            allows them (j4, j6); when False, one value per closed-form solution (the one
            nearest 0 inside the limits).
        :returns: ``(K, 6)`` joint values, rad, ``K <= 8`` without wraps (up to 32 with),
            rows ordered by branch index; ``(0, 6)`` when unreachable.
        :raises KinematicsError: on a malformed pose.
        """
        Ta = np.asarray(T, dtype=float)
        if Ta.shape != (4, 4):
            raise KinematicsError(f'inverse() takes one (4, 4) pose, got {Ta.shape}; use '
                                  'inverse_batch() for many')
        q, ok = self.solve_branches(Ta)
        q = self._canonical_in_limits(q[0])
        valid = ok[0] & self._in_limits(q)
        sols = q[valid]
        if not include_wraps or sols.shape[0] == 0:
            return np.clip(sols, self.limits[:, 0], self.limits[:, 1])
        rows = []
        for row in sols:
            variants = [row]
            for j in np.nonzero(self._max_wrap >= 1)[0]:
                new = []
                for v in variants:
                    for kk in range(-2, 3):
                        if kk == 0:
                            continue
                        val = v[j] + kk * _TWO_PI
                        if self.limits[j, 0] - LIMIT_TOLERANCE <= val <= \
                                self.limits[j, 1] + LIMIT_TOLERANCE:
                            w = v.copy()
                            w[j] = val
                            new.append(w)
                variants += new
            rows += variants
        return np.clip(np.array(rows), self.limits[:, 0], self.limits[:, 1])

    def follow(self, q_all: np.ndarray, valid: np.ndarray, q_start: np.ndarray
               ) -> Tuple[np.ndarray, np.ndarray]:
        """Joint path through ``K`` frames, each the solution nearest the previous one.

        Frame ``k`` takes, among its valid solutions shifted by :meth:`_nearest_wrap`
        toward the previous frame's joints, the one at the smallest :meth:`distance`
        (the first on a tie), clipped to the limits; a frame without a valid solution
        keeps the previous joints. The same arithmetic as those numpy methods, in a
        scalar loop: per frame it costs microseconds instead of a dozen numpy calls.

        :param q_all: ``(K, S, 6)`` solutions per frame (rad), e.g. from :meth:`classify`.
        :param valid: ``(K, S)`` bool, which solutions are usable.
        :param q_start: ``(6,)`` joints before the first frame (rad).
        :returns: ``(K, 6)`` joints (rad) and ``(K,)`` bool, whether the frame had a valid
            solution.
        """
        lo = (self.limits[:, 0] - LIMIT_TOLERANCE).tolist()
        hi = (self.limits[:, 1] + LIMIT_TOLERANCE).tolist()
        clip_lo, clip_hi = self.limits[:, 0].tolist(), self.limits[:, 1].tolist()
        wrap = [int(j) for j in np.nonzero(self._max_wrap >= 1)[0]]
        w = self.weights.tolist()
        sols = np.asarray(q_all, dtype=float).tolist()
        usable = np.asarray(valid, dtype=bool).tolist()
        prev = [float(x) for x in q_start]
        out = np.empty((len(sols), 6))
        ok = np.zeros(len(sols), dtype=bool)
        for k, (frame, use) in enumerate(zip(sols, usable)):
            best, best_d = None, math.inf
            for cand, u in zip(frame, use):
                if not u:
                    continue
                cand = list(cand)
                for j in wrap:
                    base = cand[j]
                    c = base + _TWO_PI * round((prev[j] - base) / _TWO_PI)
                    if c > hi[j]:
                        c = c - _TWO_PI
                    if c < lo[j]:
                        c = c + _TWO_PI
                    cand[j] = c if lo[j] <= c <= hi[j] else base
                acc = 0.0
                for i in range(6):
                    d = cand[i] - prev[i]
                    acc += w[i] * d * d
                dist = math.sqrt(acc)
                if dist < best_d:
                    best, best_d = cand, dist
            if best is not None:
                prev = [min(max(x, a), b) for x, a, b in zip(best, clip_lo, clip_hi)]
                ok[k] = True
            out[k] = prev
        return out, ok

    def distance(self, q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
        """Weighted joint distance ``sqrt(sum(w * (q_a - q_b)^2))``.

        :param q_a: ``(..., 6)`` rad.
        :param q_b: ``(..., 6)`` rad, broadcastable.
        :returns: distances, shape of the broadcast without the last axis.
        """
        d = np.asarray(q_a, dtype=float) - np.asarray(q_b, dtype=float)
        return np.sqrt(np.sum(self.weights * d * d, axis=-1))

    def classify(self, T: np.ndarray, q_ref: Optional[np.ndarray] = None
                 ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Solutions of many poses with validity and the reason when none is valid.

        :param T: ``(N, 4, 4)`` or ``(4, 4)`` poses of ``tool0`` in ``base_link``.
        :param q_ref: optional ``(6,)`` or ``(N, 6)`` reference for the wrap choice of j4/j6.
        :returns: ``(q, valid, reason)``: ``(N, 8, 6)`` rad (wrapped toward ``q_ref`` or 0,
            NaN where out of reach), ``(N, 8)`` bool (reachable, inside the limits and not
            wrist-singular), ``(N,)`` object array of reason strings (``'ok'`` when some
            branch is valid).
        """
        q, ok = self.solve_branches(T)
        ref = np.zeros(6) if q_ref is None else np.asarray(q_ref, dtype=float)
        if ref.ndim == 2:
            ref = ref[:, None, :]
        q = self._nearest_wrap(q, ref)
        inlim = ok & self._in_limits(q)
        nonsing = np.abs(np.sin(q[..., 4])) >= self.singularity_threshold
        valid = inlim & nonsing
        reason = np.full(q.shape[0], REASON_OK, dtype=object)
        none = ~valid.any(axis=1)
        reason[none & ~ok.any(axis=1)] = REASON_OUT_OF_REACH
        reason[none & ok.any(axis=1) & ~inlim.any(axis=1)] = REASON_JOINT_LIMIT
        reason[none & inlim.any(axis=1)] = REASON_WRIST_SINGULARITY
        q = np.where(inlim[..., None], np.clip(q, self.limits[:, 0], self.limits[:, 1]), q)
        return q, valid, reason

    def inverse_nearest(self, T: np.ndarray, q_ref: np.ndarray) -> IKResult:
        """Return the valid solution nearest ``q_ref`` (weighted joint distance).

        :param T: ``tool0`` pose in ``base_link``, ``(4, 4)``, m.
        :param q_ref: current joint values, rad, ``(6,)``.
        :returns: :class:`IKResult`; ``q`` is None with the reason when no solution is
            inside the limits and away from the wrist singularity.
        :raises KinematicsError: on malformed input.
        """
        ref, _ = _as_joints(q_ref)
        Ta = np.asarray(T, dtype=float)
        if Ta.shape != (4, 4):
            raise KinematicsError(f'inverse_nearest() takes one (4, 4) pose, got {Ta.shape}')
        q, valid, reason = self.classify(Ta, ref[0])
        sols = self.inverse(Ta)
        if not valid[0].any():
            return IKResult(None, str(reason[0]), sols, -1)
        d = np.where(valid[0], self.distance(q[0], ref[0]), np.inf)
        b = int(np.argmin(d))
        return IKResult(q[0, b].copy(), REASON_OK, sols, b)

    def inverse_batch(self, T: np.ndarray, q_ref: np.ndarray
                      ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest valid solution for each of N poses independently (vectorised).

        :param T: ``(N, 4, 4)`` poses of ``tool0`` in ``base_link``, m.
        :param q_ref: ``(6,)`` or ``(N, 6)`` reference joint values, rad.
        :returns: ``(q, reason, branch)``: ``(N, 6)`` rad (NaN rows where none is valid),
            ``(N,)`` reason strings, ``(N,)`` int branch (-1 where none).
        """
        Ta, _ = _as_poses(T)
        ref = np.asarray(q_ref, dtype=float)
        if ref.shape not in ((6,), (Ta.shape[0], 6)):
            raise KinematicsError(f'q_ref must be (6,) or ({Ta.shape[0]}, 6), got {ref.shape}')
        q, valid, reason = self.classify(Ta, ref)
        refb = ref[None, None, :] if ref.ndim == 1 else ref[:, None, :]
        d = np.where(valid, self.distance(q, refb), np.inf)
        b = np.argmin(d, axis=1)
        out = q[np.arange(Ta.shape[0]), b].copy()
        none = ~valid.any(axis=1)
        out[none] = np.nan
        b = np.where(none, -1, b)
        return out, reason, b

    def inverse_path(self, T: np.ndarray, q_start: Optional[np.ndarray] = None,
                     branch: Optional[int] = None, jump_threshold: float = math.radians(45.0)
                     ) -> 'PathIK':
        """Joint path continuous along a sequence of poses, on one branch where possible.

        The branch is chosen once for the whole path: ``branch`` if given, else the branch
        valid at the most poses (ties: the one nearest ``q_start`` at the first pose, then
        the one with the least joint travel). Joints 4 and 6 are unwrapped to stay continuous.
        Where the branch has no valid solution, the nearest valid solution of any branch is
        taken (a branch switch, reported as a joint jump).

        :param T: ``(N, 4, 4)`` poses of ``tool0`` in ``base_link``.
        :param q_start: joint values the robot starts from, rad, ``(6,)``, optional.
        :param branch: force this branch (0..7).
        :param jump_threshold: a step whose weighted joint distance exceeds this (rad) counts
            as a joint jump.
        :returns: :class:`PathIK`.
        """
        Ta, _ = _as_poses(T)
        n = Ta.shape[0]
        if branch is not None and not 0 <= int(branch) < 8:
            raise KinematicsError(f'branch must be in 0..7, got {branch}')
        start = None if q_start is None else _as_joints(q_start)[0][0]
        q_all, valid, reason = self.classify(Ta, start)
        if branch is None:
            counts = valid.sum(axis=0)
            best = np.nonzero(counts == counts.max())[0]
            if best.size > 1:
                first = np.nonzero(valid.any(axis=1))[0]
                i0 = int(first[0]) if first.size else 0
                ref = start if start is not None else np.zeros(6)
                # Closest at the first valid pose, then least travel along the path.
                score = []
                for b in best:
                    qb = q_all[:, b]
                    vb = valid[:, b]
                    qq = np.unwrap(qb[vb], axis=0) if vb.sum() > 1 else qb[vb]
                    travel = float(self.distance(qq[1:], qq[:-1]).sum()) if len(qq) > 1 \
                        else 0.0
                    d0 = float(self.distance(q_all[i0, b], ref)) if vb[i0] else 1e9
                    score.append((d0 if start is not None else 0.0, travel))
                best = best[[min(range(len(best)), key=lambda i: score[i])]]
            branch = int(best[0])
        q = np.full((n, 6), np.nan)
        br = np.full(n, -1, dtype=int)
        jumps: List[int] = []
        prev = start
        cur_branch = int(branch)
        for i in range(n):
            if not valid[i].any():
                continue
            cand = q_all[i]
            if prev is not None:
                cand = self._nearest_wrap(cand, prev)
                cand = np.where(self._in_limits(cand)[:, None], cand, q_all[i])
            if valid[i, cur_branch]:
                b = cur_branch
            else:
                ref = prev if prev is not None else np.zeros(6)
                d = np.where(valid[i], self.distance(cand, ref), np.inf)
                b = int(np.argmin(d))
            qi = np.clip(cand[b], self.limits[:, 0], self.limits[:, 1])
            if prev is not None and (b != cur_branch or
                                     float(self.distance(qi, prev)) > jump_threshold):
                if i > 0 or q_start is not None:
                    jumps.append(i)
            cur_branch = b
            q[i] = qi
            br[i] = b
            prev = qi
        unreachable = [(i, str(reason[i])) for i in range(n) if reason[i] != REASON_OK]
        return PathIK(q=q, branch=br, unreachable=unreachable, joint_jumps=jumps,
                      start_branch=int(branch))


@dataclass
class PathIK:
    """Joint path from :meth:`OPWKinematics.inverse_path`.

    :param q: ``(N, 6)`` rad, NaN rows where the pose is unreachable.
    :param branch: ``(N,)`` branch index per pose (-1 where unreachable).
    :param unreachable: ``(index, reason)`` of every unreachable pose.
    :param joint_jumps: indices whose step from the previous reachable pose switches branch
        or exceeds the jump threshold.
    :param start_branch: the branch chosen for the path.
    """

    q: np.ndarray
    branch: np.ndarray
    unreachable: List[Tuple[int, str]]
    joint_jumps: List[int]
    start_branch: int


def max_joint_speed_ratio(q_a: np.ndarray, q_b: np.ndarray, duration: float,
                          speed_limits: np.ndarray = IRB6700_SPEED_LIMITS) -> float:
    """Largest ratio of the mean joint speed of a move to the joint's speed limit.

    :param q_a: joint values at the start, rad, ``(6,)`` or ``(N, 6)``.
    :param q_b: joint values at the end, rad, same shape.
    :param duration: duration of the move(s), s, scalar or ``(N,)``; must be > 0.
    :param speed_limits: joint speed limits, rad/s, ``(6,)``.
    :returns: ``max_j |q_b - q_a|_j / (duration * v_max_j)`` over all joints (and moves);
        above 1 the move is too fast for the robot.
    :raises KinematicsError: on bad shapes or a non-positive duration.
    """
    a = np.asarray(q_a, dtype=float)
    b = np.asarray(q_b, dtype=float)
    if a.shape != b.shape or a.shape[-1:] != (6,):
        raise KinematicsError(f'q_a and q_b must both be (6,) or (N, 6), got {a.shape}, '
                              f'{b.shape}')
    dur = np.asarray(duration, dtype=float)
    if np.any(~np.isfinite(dur)) or np.any(dur <= 0.0):
        raise KinematicsError(f'duration must be > 0 s, got {duration}')
    if dur.ndim == 1:
        dur = dur[:, None]
    ratio = np.abs(b - a) / (dur * np.asarray(speed_limits, dtype=float))
    return float(np.nanmax(ratio)) if ratio.size else 0.0
