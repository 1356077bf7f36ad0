"""Reachability and collision check of a scan path in the cell, ROS-free.

:func:`check_reachability` maps scanner poses (workpiece frame) through the cell layout to
``tool0`` targets in ``base_link``, solves a joint path that stays on one IK branch where
possible, and checks collisions at every pose and at interpolated points of each move
(position linear, orientation slerp, turntable yaw linear: how the robot program moves).

:func:`paper_like_rings` builds scanner poses that mimic the paper's rings (section 3.2,
Table 2 with compensation, Table 4's deflection angles) for layout studies and tests, until
the planner's ``plan_scan`` is used instead.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_planner.core.kinds import SURFACE_CHOICES, SURFACES

from casescan_planner.core.cell import CellLayout
from casescan_scanner_sim.core.kinematics import OPWKinematics, max_joint_speed_ratio, wrap_to_pi
from casescan_scanner_sim.core.world import Contact, SimWorld
from casescan_scanner_sim.errors import ReachError

__all__ = ['ReachReport', 'check_reachability', 'max_joint_speed_ratio', 'paper_like_rings',
           'RingPoses', 'mount_equivalent_poses']


@dataclass
class ReachReport:
    """Result of :func:`check_reachability`.

    :param q: ``(N, 6)`` joint values, rad; NaN rows where the pose is unreachable.
    :param unreachable: ``(index, reason)`` per unreachable pose; reasons ``'out of reach'``,
        ``'joint limit'``, ``'wrist singularity'``.
    :param collisions: ``(index, Contact)``: a contact at pose ``index`` or on the move from
        the previous pose into it (closest contact per link pair and index).
    :param joint_jumps: indices where the joint path switches IK branch or jumps by more
        than the jump threshold from the previous reachable pose.
    :param motion_failures: ``(index, reason)`` where an interpolated point of the move into
        pose ``index`` has no valid IK solution on the current branch.
    :param branch: ``(N,)`` IK branch per pose (-1 where unreachable).
    :param yaw: ``(N,)`` turntable yaw used per pose, rad.
    :param tool0: ``(N, 4, 4)`` ``tool0`` targets in ``base_link``.
    :param start_branch: the branch chosen for the path.
    :param checked_points: number of robot configurations checked for collision.
    :param flipped: indices whose pose was turned by 180 deg about the scanner's viewing
        axis to keep the flange above the scanner (see ``allow_view_flip``).
    :param poses_used: ``(N, 4, 4)`` scanner poses (workpiece frame) actually checked, the
        flips applied; hand these to the executor.
    :param flange_below: indices whose ``tool0`` z axis points upward by more than 30 deg
        (the robot would have to hold the tool from below; with the default 90 deg bracket
        this means the scanner's y axis points up the wall: reverse that ring's travel
        direction). A hint, not a failure by itself.
    """

    q: np.ndarray
    unreachable: List[Tuple[int, str]]
    collisions: List[Tuple[int, Contact]]
    joint_jumps: List[int]
    motion_failures: List[Tuple[int, str]] = field(default_factory=list)
    branch: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    yaw: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tool0: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    start_branch: int = -1
    checked_points: int = 0
    flange_below: List[int] = field(default_factory=list)
    flipped: List[int] = field(default_factory=list)
    poses_used: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))

    @property
    def ok(self) -> bool:
        """True when every pose is reachable, collision-free, without jumps or failures."""
        return not (self.unreachable or self.collisions or self.joint_jumps
                    or self.motion_failures)

    def collision_indices(self) -> List[int]:
        """Sorted pose indices with at least one contact."""
        return sorted({i for i, _ in self.collisions})

    def summary(self) -> str:
        """One paragraph: counts, then the first problems by index with their reasons.

        :returns: text.
        """
        n = self.q.shape[0]
        lines = [f'{n} poses ({len(self.flipped)} turned about the view axis): '
                 f'{n - len(self.unreachable)} reachable, '
                 f'{len(self.unreachable)} unreachable, '
                 f'{len(self.collision_indices())} with contacts, '
                 f'{len(self.joint_jumps)} joint jumps, {len(self.motion_failures)} motion '
                 f'failures, branch {self.start_branch}, {self.checked_points} '
                 'configurations checked']
        by_reason: Dict[str, List[int]] = {}
        for i, r in self.unreachable:
            by_reason.setdefault(r, []).append(i)
        for r, idx in by_reason.items():
            lines.append(f'  {r}: {len(idx)} poses, e.g. {idx[:12]}')
        groups: Dict[Tuple[str, str, str], List[Tuple[int, float]]] = {}
        for i, c in self.collisions:
            groups.setdefault((c.link_a, c.body_b, c.link_b), []).append((i, c.distance))
        for (link_a, body_b, link_b), items in groups.items():
            other = f'{body_b}/{link_b}' if link_b else body_b
            idx = [i for i, _ in items]
            lines.append(f'  contact {link_a} - {other}: {len(idx)} poses, e.g. {idx[:12]}, '
                         f'min distance {min(d for _, d in items):.3f} m')
        if self.joint_jumps:
            lines.append(f'  joint jumps at {self.joint_jumps[:12]}')
        if self.motion_failures:
            lines.append(f'  motion failures: {self.motion_failures[:6]}')
        if self.flange_below:
            lines.append(f'  hint: tool0 z points upward at {len(self.flange_below)} poses, '
                         f'e.g. {self.flange_below[:12]} (scanner held from below; with the '
                         '90 deg bracket reverse the travel direction of those rings)')
        return '\n'.join(lines)


def _slerp(qa: np.ndarray, qb: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (x, y, z, w).

    :param qa: start ``(4,)``.
    :param qb: end ``(4,)``.
    :param t: ``(M,)`` parameters in [0, 1].
    :returns: ``(M, 4)``.
    """
    d = float(np.dot(qa, qb))
    if d < 0.0:
        qb = -qb
        d = -d
    t = np.asarray(t, dtype=float)[:, None]
    if d > 0.9995:
        out = qa + t * (qb - qa)
        return out / np.linalg.norm(out, axis=1, keepdims=True)
    theta = math.acos(min(1.0, d))
    s = math.sin(theta)
    return (np.sin((1.0 - t) * theta) * qa + np.sin(t * theta) * qb) / s


def _interpolate(Pa: np.ndarray, Pb: np.ndarray, ya: float, yb: float, max_step: float,
                 max_angle: float) -> Tuple[np.ndarray, np.ndarray]:
    """Intermediate poses (excluding both ends) of the move ``Pa -> Pb``.

    :returns: ``(M, 4, 4)`` poses and ``(M,)`` yaws.
    """
    dp = float(np.linalg.norm(Pb[:3, 3] - Pa[:3, 3]))
    qa = tf.quat_from_matrix(Pa[:3, :3])
    qb = tf.quat_from_matrix(Pb[:3, :3])
    ang = float(tf.quat_angle_between(qa, qb))
    steps = int(max(math.ceil(dp / max_step), math.ceil(ang / max_angle),
                    math.ceil(abs(yb - ya) / max_angle), 1))
    if steps <= 1:
        return np.zeros((0, 4, 4)), np.zeros(0)
    t = np.arange(1, steps) / steps
    quats = _slerp(qa, qb, t)
    P = np.zeros((t.size, 4, 4))
    P[:, :3, :3] = tf.matrix_from_quat(quats)
    P[:, :3, 3] = Pa[:3, 3] + t[:, None] * (Pb[:3, 3] - Pa[:3, 3])
    P[:, 3, 3] = 1.0
    return P, ya + t * (yb - ya)


def check_reachability(poses_workpiece: np.ndarray, layout: CellLayout,
                       kin: Optional[OPWKinematics] = None,
                       q_start: Optional[Sequence[float]] = None,
                       positioner_yaw: Optional[Sequence[Optional[float]]] = None,
                       world: Optional[SimWorld] = None, check_collision: bool = True, *,
                       casing_mesh=None, interpolate: bool = True, max_step: float = 0.05,
                       max_angle_step: float = math.radians(5.0),
                       jump_threshold: float = math.radians(45.0),
                       margin: Optional[float] = None,
                       allow_view_flip: bool = True) -> ReachReport:
    """Check that the robot reaches every scanner pose without collision.

    :param poses_workpiece: ``(N, 4, 4)`` scanner poses in the workpiece frame, in path order.
    :param layout: the cell.
    :param kin: kinematics (default IRB 6700).
    :param q_start: joint values the robot starts from, rad (guides the branch choice).
    :param positioner_yaw: ``(N,)`` turntable yaw per pose, rad (None entries or None = 0).
    :param world: a :class:`SimWorld` of this layout to use for the collision checks; when
        None and ``check_collision``, one is built from ``casing_mesh`` and closed again.
    :param check_collision: run the collision checks.
    :param casing_mesh: casing mesh for a world built here; default: the planner's paper
        casing (features on, 10 mm mesh).
    :param interpolate: also check points between consecutive poses.
    :param max_step: interpolation step along the path, m.
    :param max_angle_step: interpolation step of orientation and yaw, rad.
    :param jump_threshold: weighted joint step (rad) above which a step counts as a jump.
    :param margin: clearance, m; None = the layout's.
    :param allow_view_flip: turn a pose by 180 deg about its viewing axis when that keeps
        the flange above the scanner (see :func:`mount_equivalent_poses`).
    :returns: :class:`ReachReport`.
    :raises ReachError: on malformed input.
    """
    P = np.asarray(poses_workpiece, dtype=float)
    if P.ndim != 3 or P.shape[1:] != (4, 4) or P.shape[0] == 0:
        raise ReachError(f'poses_workpiece must be (N, 4, 4) with N >= 1, got {P.shape}')
    if not np.all(np.isfinite(P)):
        raise ReachError('poses_workpiece contains non-finite values')
    n = P.shape[0]
    if positioner_yaw is None:
        yaw = np.zeros(n)
    else:
        ylist = list(positioner_yaw)
        if len(ylist) != n:
            raise ReachError(f'positioner_yaw needs one value per pose ({n}), got '
                             f'{len(ylist)}')
        yaw = np.array([0.0 if y is None else float(y) for y in ylist])
        if not np.all(np.isfinite(yaw)):
            raise ReachError('positioner_yaw contains non-finite values')
    kin = kin or OPWKinematics()
    base_inv = layout.base_from_world()
    mount_inv = tf.invert_transform(layout.scanner_mount)
    W = layout.world_from_workpiece_batch(yaw)
    flipped: List[int] = []
    if allow_view_flip:
        P, flip = mount_equivalent_poses(P, layout, yaw)
        flipped = [int(i) for i in np.nonzero(flip)[0]]
    targets = base_inv[None] @ W @ P @ mount_inv[None]
    path = kin.inverse_path(targets, q_start=q_start, jump_threshold=jump_threshold)
    tool_z_world = (W @ P @ mount_inv[None])[:, 2, 2]
    flange_below = [int(i) for i in np.nonzero(tool_z_world > math.sin(math.radians(30.0)))[0]]
    report = ReachReport(q=path.q, unreachable=path.unreachable, collisions=[],
                         joint_jumps=path.joint_jumps, branch=path.branch, yaw=yaw,
                         tool0=targets, start_branch=path.start_branch,
                         flange_below=flange_below, flipped=flipped, poses_used=P)
    own_world = None
    if check_collision:
        if world is None:
            if casing_mesh is None:
                from casescan_planner.core.casing import paper_casing
                casing_mesh = paper_casing(with_features=True).mesh(spacing=0.01)
            own_world = SimWorld(layout, casing_mesh)
            world = own_world
        try:
            _check_collisions(report, P, yaw, layout, kin, world, interpolate, max_step,
                              max_angle_step, margin)
        finally:
            if own_world is not None:
                own_world.close()
    if interpolate and not check_collision:
        _check_motions_ik(report, P, yaw, layout, kin, max_step, max_angle_step)
    return report


#: 180 deg about the scanner's z (viewing) axis.
_FLIP_Z = np.diag([-1.0, -1.0, 1.0, 1.0])


def mount_equivalent_poses(poses_workpiece: np.ndarray, layout: CellLayout,
                           positioner_yaw: Optional[np.ndarray] = None
                           ) -> Tuple[np.ndarray, np.ndarray]:
    """Turn poses by 180 deg about their viewing axis where that keeps the flange on top.

    The scanner's field (0.25 m x 0.275 m, fan and sector symmetric about the viewing axis)
    and its laser pattern are symmetric under a half turn about z, so a pose and its half
    turn measure the same surface; only the robot's side of the scanner differs. With an
    angled bracket the planner's frame convention (x = travel direction) can put the flange
    below the scanner (e.g. inner rings travelling counter-clockwise have y up): those poses
    are replaced by their half turn whenever it makes the ``tool0`` z axis point more
    downward in the world.

    :param poses_workpiece: ``(N, 4, 4)`` scanner poses in the workpiece frame.
    :param layout: cell (mount, workpiece placement).
    :param positioner_yaw: ``(N,)`` turntable yaw, rad (None = layout yaw).
    :returns: ``(poses, flipped)``: the poses to use ``(N, 4, 4)`` and a ``(N,)`` bool mask.
    """
    P = np.asarray(poses_workpiece, dtype=float)
    yaw = np.full(P.shape[0], layout.yaw) if positioner_yaw is None else \
        np.asarray(positioner_yaw, dtype=float)
    W = layout.world_from_workpiece_batch(yaw)
    mount_inv = tf.invert_transform(layout.scanner_mount)
    up_now = (W @ P @ mount_inv[None])[:, 2, 2]
    up_flip = (W @ P @ _FLIP_Z[None] @ mount_inv[None])[:, 2, 2]
    flip = up_flip < up_now - 1e-9
    out = P.copy()
    out[flip] = P[flip] @ _FLIP_Z
    return out, flip


def _move_targets(Pa, Pb, ya, yb, layout, max_step, max_angle):
    Pm, ym = _interpolate(Pa, Pb, ya, yb, max_step, max_angle)
    if Pm.shape[0] == 0:
        return Pm, ym
    W = layout.world_from_workpiece_batch(ym)
    return layout.base_from_world()[None] @ W @ Pm @ \
        tf.invert_transform(layout.scanner_mount)[None], ym


def _solve_move(kin: OPWKinematics, targets: np.ndarray, q_prev: np.ndarray, branch: int
                ) -> Tuple[np.ndarray, Optional[str]]:
    """Joint values along a move, staying continuous with ``q_prev`` on ``branch``."""
    q_all, valid, reason = kin.classify(targets, q_prev)
    out = np.full((targets.shape[0], 6), np.nan)
    prev = q_prev
    for k in range(targets.shape[0]):
        if not valid[k].any():
            return out[:k], str(reason[k])
        cand = kin._nearest_wrap(q_all[k], prev)
        b = branch if valid[k, branch] else int(np.argmin(
            np.where(valid[k], kin.distance(cand, prev), np.inf)))
        if b != branch:
            return out[:k], 'branch change inside the move'
        out[k] = np.clip(cand[b], kin.limits[:, 0], kin.limits[:, 1])
        prev = out[k]
    return out, None


def _check_motions_ik(report, P, yaw, layout, kin, max_step, max_angle) -> None:
    q = report.q
    for i in range(1, P.shape[0]):
        if np.isnan(q[i - 1, 0]) or np.isnan(q[i, 0]) or i in report.joint_jumps:
            continue
        targets, _ = _move_targets(P[i - 1], P[i], yaw[i - 1], yaw[i], layout, max_step,
                                   max_angle)
        if targets.shape[0]:
            _, fail = _solve_move(kin, targets, q[i - 1], int(report.branch[i]))
            if fail:
                report.motion_failures.append((i, fail))


def _check_collisions(report: ReachReport, P: np.ndarray, yaw: np.ndarray,
                      layout: CellLayout, kin: OPWKinematics, world: SimWorld,
                      interpolate: bool, max_step: float, max_angle: float,
                      margin: Optional[float]) -> None:
    q = report.q
    saved_q, saved_yaw = world.joints, world.positioner_yaw
    current_yaw = None
    count = 0
    found: Dict[Tuple[int, str, str, str], Contact] = {}

    def check(index: int, qq: np.ndarray, yy: float) -> None:
        nonlocal current_yaw, count
        if current_yaw is None or yy != current_yaw:
            world.set_positioner_yaw(yy)
            current_yaw = yy
        world.set_joints(qq)
        count += 1
        for c in world.check_collisions(margin):
            key = (index, c.link_a, c.body_b, c.link_b)
            if key not in found or c.distance < found[key].distance:
                found[key] = c

    try:
        for i in range(P.shape[0]):
            if np.isnan(q[i, 0]):
                continue
            if interpolate and i > 0 and not np.isnan(q[i - 1, 0]) and \
                    i not in report.joint_jumps:
                targets, ym = _move_targets(P[i - 1], P[i], yaw[i - 1], yaw[i], layout,
                                            max_step, max_angle)
                if targets.shape[0]:
                    qm, fail = _solve_move(kin, targets, q[i - 1], int(report.branch[i]))
                    if fail:
                        report.motion_failures.append((i, fail))
                    for k in range(qm.shape[0]):
                        check(i, qm[k], float(ym[k]))
            check(i, q[i], float(yaw[i]))
    finally:
        world.set_positioner_yaw(saved_yaw)
        world.set_joints(saved_q)
    report.collisions = sorted(((k[0], c) for k, c in found.items()),
                               key=lambda ic: (ic[0], ic[1].distance))
    report.checked_points = count


# ------------------------------------------------------------------ paper-like rings
@dataclass
class RingPoses:
    """Scanner poses of paper-like rings.

    :param poses: ``(N, 4, 4)`` scanner poses in the workpiece frame.
    :param segment: ``(N,)`` id of the linear scan move each pose belongs to.
    :param ring: ``(N,)`` ring index (0 = bottom) per pose.
    :param inner: ``(N,)`` True for inner-wall poses.
    """

    poses: np.ndarray
    segment: np.ndarray
    ring: np.ndarray
    inner: np.ndarray


def paper_like_rings(surfaces: str = 'both', bottom_radius: float = 0.425,
                     height: float = 0.60, cone_angle: float = math.atan(1.0 / 8.0),
                     wall: float = 0.004, standoff: float = 0.30,
                     field_height: float = 0.275,
                     gammas_deg: Sequence[float] = (5.5, 6.0, 6.5),
                     points_per_move: int = 3, direction: int = 1,
                     azimuth_range: Optional[Tuple[float, float]] = None) -> RingPoses:
    """Scanner poses that mimic the paper's compensated rings (Table 2 H_iv, Table 4 gamma).

    Ring ``i`` (1-based) sits at ``H_iv = (2i - 1) (field_height / 2) cos(beta) (1 - v)``
    with ``v = (ceil(m) - m) / ceil(m)``, ``m = H / (field_height cos(beta))`` (Eq. 11, 16,
    17). Each ring is ``ceil(360 / gamma)`` linear moves along the tangent of the offset
    circle, length ``(R + AW) tan(gamma)`` (Eq. 2), starting at the tangent point at azimuth
    ``k gamma``; ``points_per_move`` poses per move. Scanner z is normal to the wall (inward
    for the outer wall, outward for the inner wall), x along the travel direction, y = z x x.

    :param surfaces: ``'outer'``, ``'inner'`` or ``'both'`` (outer rings first).
    :param bottom_radius: outer radius at z = 0, m.
    :param height: casing height, m.
    :param cone_angle: half-angle, rad.
    :param wall: wall thickness, m (inner radius = outer - wall / cos(beta)).
    :param standoff: AW, m.
    :param field_height: vertical field, m.
    :param gammas_deg: deflection angle per ring, deg (the last value repeats).
    :param points_per_move: poses per linear move (>= 2).
    :param direction: +1 counter-clockwise travel (the paper's rot(z, +gamma)), -1 clockwise.
    :param azimuth_range: optional ``(lo, hi)`` rad: keep only moves starting inside.
    :returns: :class:`RingPoses`.
    :raises ReachError: on bad arguments.
    """
    if surfaces not in SURFACE_CHOICES:
        raise ReachError(f'surfaces must be one of {SURFACE_CHOICES}, got {surfaces!r}')
    if points_per_move < 2 or direction not in (1, -1):
        raise ReachError('points_per_move must be >= 2 and direction +1 or -1')
    beta = cone_angle
    m = height / (field_height * math.cos(beta))
    mc = math.ceil(m - 1e-9)
    v = (mc - m) / mc
    poses, seg, rings, inner = [], [], [], []
    seg_id = 0
    kinds = list(SURFACES) if surfaces == 'both' else [surfaces]
    for kind in kinds:
        for i in range(1, mc + 1):
            h = (2 * i - 1) * (field_height / 2.0) * math.cos(beta) * (1.0 - v)
            gamma = math.radians(gammas_deg[min(i - 1, len(gammas_deg) - 1)])
            n_moves = int(math.ceil(360.0 / math.degrees(gamma) - 1e-9))
            if kind == 'outer':
                r_wall = bottom_radius + h * math.tan(beta)
            else:
                r_wall = bottom_radius - wall / math.cos(beta) + h * math.tan(beta)
            length = (r_wall + standoff) * math.tan(gamma)
            for k in range(n_moves):
                phi = direction * k * gamma
                if azimuth_range is not None:
                    a = wrap_to_pi(phi)
                    if not azimuth_range[0] <= a <= azimuth_range[1]:
                        continue
                er = np.array([math.cos(phi), math.sin(phi), 0.0])
                ephi = np.array([-math.sin(phi), math.cos(phi), 0.0])
                ez = np.array([0.0, 0.0, 1.0])
                n_out = math.cos(beta) * er - math.sin(beta) * ez    # outward wall normal
                wall_pt = r_wall * er + h * ez
                if kind == 'outer':
                    z = -n_out
                    start = wall_pt + standoff * n_out
                else:
                    z = n_out
                    start = wall_pt - standoff * n_out
                x = direction * ephi
                y = np.cross(z, x)
                for s in np.linspace(0.0, length, points_per_move):
                    T = np.eye(4)
                    T[:3, 0], T[:3, 1], T[:3, 2] = x, y, z
                    T[:3, 3] = start + s * x
                    poses.append(T)
                    seg.append(seg_id)
                    rings.append(i - 1)
                    inner.append(kind == 'inner')
                seg_id += 1
    return RingPoses(np.array(poses), np.array(seg), np.array(rings), np.array(inner))


def describe_unreachable(report: ReachReport) -> str:
    """Compact text of the unreachable poses by reason (for test messages and logs).

    :param report: a report.
    :returns: text, ``'all reachable'`` when nothing is missing.
    """
    if not report.unreachable:
        return 'all reachable'
    groups: Dict[str, List[int]] = {}
    for i, r in report.unreachable:
        groups.setdefault(r, []).append(i)
    return '; '.join(f'{r}: {idx}' for r, idx in groups.items())
