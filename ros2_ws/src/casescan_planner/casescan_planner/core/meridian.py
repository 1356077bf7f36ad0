"""The part in its meridian plane: clearance of the scanner body, lines of sight, transits.

A body of revolution is its wall section in the half-plane ``(r, z)`` (:mod:`.profile`), and
the distance of any point of space to the solid is the distance of its ``(hypot(x, y), z)``
to the section polygon: rotating about the axis is an isometry. So every clearance question
of the planner becomes 2-D:

* **Obstacles.** The wall section, plus the *support*: the part stands on a fixture on the
  positioner, so nothing of the scanner may go below the part's base plane ``z_min``
  within the base's outer radius plus ``support_margin`` (a rectangle reaching
  ``support_depth`` down).
* **Scanner body.** :class:`~.scanner.ScannerBody` (the box behind the TCP) sampled on its
  surface about every 2 cm and inside about every 4 cm; a pose is clear when every sample
  is at least ``clearance`` outside every obstacle (with a bounding-sphere shortcut); any
  point of the box is then at least ``clearance - surface_step / sqrt(2)`` (6 mm at the
  defaults) away. The
  samples are 3-D points mapped to ``(r, z)``, so the box's extent along the direction of
  travel is exact (it matters inside a bore).
* **Lines of sight** of the laser in the meridian plane (the vertical sector at the pose's
  azimuth): :meth:`Meridian.first_hit` finds the first edge a ray meets.
* **Moves.** A linear move (position interpolated linearly, orientation by slerp, as the
  robot program runs it) is clear when its poses sampled every ``step`` are clear.

Frames: workpiece (z up the axis from the bottom rim), m, rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_planner.core.profile import WallProfile
from casescan_planner.core.scanner import SCANNER_BODY, ScannerBody

#: Default distance the scanner body keeps from the part and the support, m.
BODY_CLEARANCE = 0.02
#: The support (fixture) keep-out reaches this far beyond the base's outer radius, m (the
#: body keeps ``clearance`` from it as well).
SUPPORT_MARGIN = 0.0
#: Depth of the support keep-out below the base plane, m.
SUPPORT_DEPTH = 2.0
#: Pose spacing along a move for the clearance check, m.
MOVE_STEP = 0.01
#: Edge index :meth:`Meridian.first_hit` returns for the support keep-out.
SUPPORT_EDGE = -2


def body_samples(body: ScannerBody = SCANNER_BODY, surface_step: float = 0.02,
                 inner_step: float = 0.04) -> np.ndarray:
    """Sample points of the scanner body in the scanner frame.

    :param body: the body box.
    :param surface_step: spacing on the six faces, m.
    :param inner_step: spacing of the interior grid, m.
    :returns: ``(M, 3)`` points, m.
    """
    sx, sy, sz = body.size
    lo = np.array([-sx / 2.0, -sy / 2.0, -sz])
    hi = np.array([sx / 2.0, sy / 2.0, 0.0])

    def axis(k: int, step: float) -> np.ndarray:
        n = max(2, int(math.ceil((hi[k] - lo[k]) / step)) + 1)
        return np.linspace(lo[k], hi[k], n)

    pts = []
    for k in range(3):
        others = [j for j in range(3) if j != k]
        a, b = np.meshgrid(axis(others[0], surface_step), axis(others[1], surface_step),
                           indexing='ij')
        for value in (lo[k], hi[k]):
            p = np.empty((a.size, 3))
            p[:, k] = value
            p[:, others[0]] = a.ravel()
            p[:, others[1]] = b.ravel()
            pts.append(p)
    g = np.stack(np.meshgrid(axis(0, inner_step), axis(1, inner_step), axis(2, inner_step),
                             indexing='ij'), axis=-1).reshape(-1, 3)
    pts.append(g)
    return np.unique(np.round(np.vstack(pts), 12), axis=0)


@dataclass(frozen=True)
class Obstacle:
    """A closed polygon in the meridian plane.

    :param name: what it is (for messages).
    :param loop: ``(N, 2)`` vertices ``(r, z)``, m (either orientation).
    """

    name: str
    loop: np.ndarray


class Meridian:
    """Obstacles of the meridian plane and the clearance tests on them (module docstring).

    :param profile: the part's wall section (workpiece frame).
    :param body: the scanner body.
    :param clearance: distance the body keeps, m.
    :param support_margin: see the module docstring, m.
    :param support_depth: see the module docstring, m.
    """

    def __init__(self, profile: WallProfile, body: ScannerBody = SCANNER_BODY,
                 clearance: float = BODY_CLEARANCE, support_margin: float = SUPPORT_MARGIN,
                 support_depth: float = SUPPORT_DEPTH) -> None:
        """Build the obstacle edges and the body samples."""
        self.profile = profile
        self.body = body
        self.clearance = float(clearance)
        base = profile.vertices[np.isclose(profile.vertices[:, 1], profile.z_min)]
        r_base = float(base[:, 0].max()) + support_margin
        z0 = profile.z_min
        support = np.array([[0.0, z0], [r_base, z0], [r_base, z0 - support_depth],
                            [0.0, z0 - support_depth]])
        self.obstacles: Tuple[Obstacle, ...] = (Obstacle('part', profile.vertices),
                                                Obstacle('support', support))
        a, b, owner, edge = [], [], [], []
        for k, ob in enumerate(self.obstacles):
            v = np.asarray(ob.loop, dtype=float)
            a.append(v)
            b.append(np.roll(v, -1, axis=0))
            owner.append(np.full(len(v), k))
            edge.append(np.arange(len(v)) if k == 0 else np.full(len(v), SUPPORT_EDGE))
        self._a = np.vstack(a)
        self._b = np.vstack(b)
        self._owner = np.concatenate(owner)
        self._edge = np.concatenate(edge)
        self._samples = body_samples(body)
        # a coarse set first: a pose whose coarse samples keep clearance + the coarse set's
        # covering radius is clear, one with a coarse sample inside the clearance is not
        self._coarse = body_samples(body, 0.05, 0.1)
        dense = body_samples(body, 0.005, 1.0)
        d2 = ((dense[:, None, :] - self._coarse[None, :, :]) ** 2).sum(axis=2)
        self._coarse_reach = float(np.sqrt(d2.min(axis=1)).max()) + 0.005 / math.sqrt(2.0)
        sx, sy, sz = body.size
        self._centre = np.array([0.0, 0.0, -sz / 2.0])
        self._radius = 0.5 * math.sqrt(sx * sx + sy * sy + sz * sz)

    # ------------------------------------------------------------------ distances
    def signed_distance(self, rz: np.ndarray) -> np.ndarray:
        """Distance of meridian points to the obstacles, negative inside one.

        :param rz: ``(M, 2)`` points ``(r, z)``, m.
        :returns: ``(M,)`` signed distances, m.
        """
        p = np.asarray(rz, dtype=float).reshape(-1, 2)
        out = np.empty(len(p))
        ar, az = self._a[:, 0], self._a[:, 1]
        er, ez = self._b[:, 0] - ar, self._b[:, 1] - az
        ee = np.maximum(er * er + ez * ez, 1e-300)
        for start in range(0, len(p), 8192):
            q = p[start:start + 8192]
            pr = q[:, 0:1] - ar                                             # (M, E)
            pz = q[:, 1:2] - az
            t = np.clip((pr * er + pz * ez) / ee, 0.0, 1.0)
            dr = pr - t * er
            dz = pz - t * ez
            dist = np.sqrt((dr * dr + dz * dz).min(axis=1))
            # even-odd rule per obstacle (crossings of a ray toward +r)
            cross = (az > q[:, 1:2]) != (self._b[:, 1] > q[:, 1:2])
            with np.errstate(divide='ignore', invalid='ignore'):
                r_at = ar + pz * er / ez
            hit = cross & (r_at > q[:, 0:1])
            inside = np.zeros(len(q), dtype=bool)
            for k in range(len(self.obstacles)):
                inside |= (np.count_nonzero(hit[:, self._owner == k], axis=1) % 2) == 1
            out[start:start + 8192] = np.where(inside, -dist, dist)
        return out

    def point_clearance(self, points: np.ndarray) -> np.ndarray:
        """Signed clearance of 3-D points (workpiece frame) from the obstacles, m.

        :param points: ``(M, 3)`` points.
        :returns: ``(M,)`` signed distances (negative: inside the part or the support).
        """
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        return self.signed_distance(np.column_stack([np.hypot(p[:, 0], p[:, 1]), p[:, 2]]))

    def poses_clear(self, positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        """Whether the body at each pose keeps :attr:`clearance` from every obstacle.

        :param positions: ``(K, 3)`` TCP positions, m.
        :param rotations: ``(K, 3, 3)`` scanner orientations (columns x, y, z).
        :returns: ``(K,)`` bool.
        """
        P = np.asarray(positions, dtype=float).reshape(-1, 3)
        R = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
        centre = P + R @ self._centre
        ok = self.point_clearance(centre) >= self._radius + self.clearance
        todo = np.flatnonzero(~ok)
        fine: List[int] = []
        for start in range(0, todo.size, 64):
            idx = todo[start:start + 64]
            pts = P[idx, None, :] + np.einsum('kij,mj->kmi', R[idx], self._coarse)
            c = self.point_clearance(pts.reshape(-1, 3)).reshape(len(idx), -1).min(axis=1)
            ok[idx] = c >= self.clearance + self._coarse_reach
            fine += [int(i) for i, ci in zip(idx, c)
                     if self.clearance <= ci < self.clearance + self._coarse_reach]
        for start in range(0, len(fine), 16):
            idx = np.asarray(fine[start:start + 16], dtype=int)
            pts = P[idx, None, :] + np.einsum('kij,mj->kmi', R[idx], self._samples)
            c = self.point_clearance(pts.reshape(-1, 3)).reshape(len(idx), -1)
            ok[idx] = c.min(axis=1) >= self.clearance
        return ok

    def pose_clearance(self, position: np.ndarray, rotation: np.ndarray) -> float:
        """Smallest signed clearance of the body at one pose, m.

        :param position: ``(3,)`` TCP position.
        :param rotation: ``(3, 3)`` orientation.
        :returns: the clearance (negative: the body intersects an obstacle).
        """
        pts = np.asarray(position, dtype=float) + self._samples @ np.asarray(rotation).T
        return float(self.point_clearance(pts).min())

    def move_clear(self, p0: np.ndarray, q0: np.ndarray, p1: np.ndarray, q1: np.ndarray,
                   step: float = MOVE_STEP) -> bool:
        """Whether a linear move (slerped orientation) keeps the body clear.

        :param p0: start position ``(3,)``, m.
        :param q0: start quaternion (x, y, z, w).
        :param p1: end position.
        :param q1: end quaternion.
        :param step: pose spacing, m (the rotation is sampled every 2 deg as well).
        :returns: True if every sampled pose is clear.
        """
        p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
        length = float(np.linalg.norm(p1 - p0))
        angle = float(tf.quat_angle_between(q0, q1))
        n = max(2, int(math.ceil(max(length / step, angle / math.radians(2.0)))) + 1)
        s = np.linspace(0.0, 1.0, n)
        pos = p0 + s[:, None] * (p1 - p0)
        rot = tf.matrix_from_quat(tf.quat_slerp(q0, q1, s))
        return bool(np.all(self.poses_clear(pos, rot)))

    def path_clear(self, positions: Sequence[np.ndarray], quats: Sequence[np.ndarray],
                   step: float = MOVE_STEP) -> bool:
        """Whether every move of a waypoint chain is clear (:meth:`move_clear`)."""
        return all(self.move_clear(positions[k], quats[k], positions[k + 1], quats[k + 1],
                                   step) for k in range(len(positions) - 1))

    # ------------------------------------------------------------------ sight
    def first_hit(self, origins: np.ndarray, directions: np.ndarray
                  ) -> Tuple[np.ndarray, np.ndarray]:
        """First obstacle edge each meridian ray meets.

        :param origins: ``(r, z)`` start of every ray, ``(2,)`` or ``(M, 2)``, m.
        :param directions: ``(M, 2)`` unit directions ``(dr, dz)``.
        :returns: ``(t, edge)``: distances (inf: no hit) and the profile segment index hit
            (:data:`SUPPORT_EDGE` for the support, -1 for none).
        """
        d = np.asarray(directions, dtype=float).reshape(-1, 2)
        o = np.broadcast_to(np.asarray(origins, dtype=float).reshape(-1, 2), d.shape)
        e = self._b - self._a
        den = d[:, 0:1] * e[None, :, 1] - d[:, 1:2] * e[None, :, 0]         # (M, E)
        ao = self._a[None] - o[:, None, :]                                  # (M, E, 2)
        with np.errstate(divide='ignore', invalid='ignore'):
            t = (ao[..., 0] * e[None, :, 1] - ao[..., 1] * e[None, :, 0]) / den
            s = (ao[..., 0] * d[:, 1:2] - ao[..., 1] * d[:, 0:1]) / den
        ok = (np.abs(den) > 1e-15) & (t > 1e-9) & (s >= -1e-9) & (s <= 1.0 + 1e-9)
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        best = t[np.arange(len(d)), k]
        edge = np.where(np.isfinite(best), self._edge[k], -1)
        return best, edge

    def sees(self, origins: np.ndarray, targets: np.ndarray, segment: int,
             tol: float = 1e-6) -> np.ndarray:
        """Whether the straight lines from the origins reach points of one profile segment.

        :param origins: ``(r, z)`` of the eye, ``(2,)`` or one per target ``(M, 2)``, m.
        :param targets: ``(M, 2)`` points on segment ``segment``, m.
        :param segment: profile segment index.
        :param tol: length tolerance, m.
        :returns: ``(M,)`` bool: the first obstacle met is that segment, at the point.
        """
        tg = np.asarray(targets, dtype=float).reshape(-1, 2)
        o = np.broadcast_to(np.asarray(origins, dtype=float).reshape(-1, 2), tg.shape)
        v = tg - o
        dist = np.linalg.norm(v, axis=1)
        t, edge = self.first_hit(o, v / np.maximum(dist, 1e-300)[:, None])
        return (t >= dist - tol) | ((edge == segment) & (np.abs(t - dist) <= 1e-4))


def in_bore(profile: WallProfile, point: Sequence[float]) -> Optional[bool]:
    """Whether a meridian point lies in the bore (nearer the axis than the wall section).

    :param profile: the wall section.
    :param point: ``(r, z)``, m.
    :returns: True inside the bore, False outside the part, None above or below the part.
    """
    r, z = float(point[0]), float(point[1])
    if z < profile.z_min or z > profile.z_max:
        return None
    return bool(r < float(profile.inner_radius(np.array([z]))[0]))


@dataclass(frozen=True)
class Waypoint:
    """One pose of a transit between rings.

    :param position: ``(3,)`` TCP position, m.
    :param quat: ``(4,)`` orientation (x, y, z, w).
    :param kind: ``'retreat'`` (leaving a ring, its orientation) or ``'approach'``
        (toward the next, its orientation).
    """

    position: np.ndarray
    quat: np.ndarray
    kind: str


def transit(meridian: Meridian, pa: np.ndarray, qa: np.ndarray, back_a: np.ndarray,
            pb: np.ndarray, qb: np.ndarray, back_b: np.ndarray, top: float,
            outside_radius: float) -> Optional[List[Waypoint]]:
    """Find a collision-free way from the end pose of one ring to the start of the next.

    Both poses lie in the meridian plane at azimuth 0 (every ring starts and ends at its
    tangent point on the ``+x`` axis), so the way is planned in that plane. Candidates, the
    first whose every move keeps the body clear (:meth:`Meridian.move_clear`) is taken:

    1. the direct move ``A -> B`` (returned as ``[]``: the caller's rise);
    2. back off ``A`` to ``back_a``, across to ``back_b``, in to ``B``;
    3. over the top: ``back_a``, up to ``z = top``, across at ``top`` above ``back_b``,
       down to ``back_b``, in to ``B`` (the paper's transfer from the outer to the inner
       wall over the rim);
    4. around the outside: ``back_a``, out to ``r = outside_radius``, along it to the
       height of ``back_b``, in to ``back_b`` and ``B``;
    5. around the outside and over the top.

    :param meridian: obstacles and body.
    :param pa: ``(3,)`` end position of the ring left, m.
    :param qa: its orientation.
    :param back_a: where it backs off to, ``(3,)``.
    :param pb: start position of the next ring.
    :param qb: its orientation.
    :param back_b: where that ring is approached from.
    :param top: height of the transfers over the part, m.
    :param outside_radius: radius of the way around the outside, m.
    :returns: the waypoints between ``A`` and ``B`` (``B`` itself not included; ``[]`` for
        the direct move), or None when no candidate is clear.
    """
    pa, pb = np.asarray(pa, dtype=float), np.asarray(pb, dtype=float)
    ba, bb = np.asarray(back_a, dtype=float), np.asarray(back_b, dtype=float)

    def at(p: np.ndarray, r: Optional[float] = None, z: Optional[float] = None) -> np.ndarray:
        out = p.copy()
        if r is not None:
            rr = math.hypot(p[0], p[1])
            if rr > 1e-12:
                out[:2] = p[:2] * (r / rr)
            else:
                out[:2] = (r, 0.0)
        if z is not None:
            out[2] = z
        return out

    up_a = at(ba, z=max(top, float(ba[2])))
    up_b = at(bb, z=max(top, float(bb[2])))
    out_a = at(ba, r=max(outside_radius, math.hypot(ba[0], ba[1])))
    out_b = at(bb, r=max(outside_radius, math.hypot(bb[0], bb[1])))
    cands: List[List[Tuple[np.ndarray, str]]] = [
        [],
        [(ba, 'retreat'), (bb, 'approach')],
        [(ba, 'retreat'), (up_a, 'retreat'), (up_b, 'approach'), (bb, 'approach')],
        [(ba, 'retreat'), (out_a, 'retreat'), (at(out_a, z=float(out_b[2])), 'approach'),
         (out_b, 'approach'), (bb, 'approach')],
        [(ba, 'retreat'), (out_a, 'retreat'), (at(out_a, z=max(top, float(out_a[2]))),
                                               'retreat'),
         (at(out_b, z=max(top, float(out_b[2]))), 'approach'), (out_b, 'approach'),
         (bb, 'approach')],
    ]
    for cand in cands:
        pts: List[Tuple[np.ndarray, str]] = []
        for p, kind in cand:
            if pts and float(np.linalg.norm(p - pts[-1][0])) <= 1e-9:
                continue
            if not pts and float(np.linalg.norm(p - pa)) <= 1e-9:
                continue
            pts.append((p, kind))
        if pts and float(np.linalg.norm(pts[-1][0] - pb)) <= 1e-9:
            pts = pts[:-1]
        way = [Waypoint(p, qa if kind == 'retreat' else qb, kind) for p, kind in pts]
        chain_p = [pa] + [w.position for w in way] + [pb]
        chain_q = [qa] + [w.quat for w in way] + [qb]
        if meridian.path_clear(chain_p, chain_q):
            return way
    return None
