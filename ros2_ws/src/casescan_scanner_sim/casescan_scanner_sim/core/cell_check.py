"""The robot cell's answer for scanner poses: reachable, collision-free, tracked (ROS-free).

:class:`CellModels` builds the simulator's models of a cell and a casing once (PyBullet
world, optical tracker, inverse kinematics); :func:`cell_masks` asks them, for scanner
poses sampled along a plan (:mod:`.plan_samples`), whether the robot reaches each pose
with joints continuous along the path (IK nearest to the previous joints, as the executor
does), without contact, and whether the tracker then sees the scanner.

Frames: poses in the workpiece frame, the cell in the world frame; m, rad.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, List, Optional

import numpy as np

from casescan_scanner_sim.core.cell import CellLayout
from casescan_scanner_sim.core.plan_samples import ScanSamples


class CellModels:
    """World, tracker and kinematics of a cell and casing, built once.

    :param casing: casing (its mesh at 10 mm for the collision world).
    :param layout: cell layout.
    """

    def __init__(self, casing: Any, layout: CellLayout) -> None:
        """Build the PyBullet world, the tracker and the kinematics."""
        from casescan_scanner_sim.core.kinematics import OPWKinematics
        from casescan_scanner_sim.core.tracker import TrackerModel
        from casescan_scanner_sim.core.world import SimWorld
        mesh = casing.mesh(0.01)
        self.layout = layout
        self.world = SimWorld(layout, mesh)
        self.tracker = TrackerModel(layout.tracker)
        self.kin = OPWKinematics()

    def close(self) -> None:
        """Release the world."""
        self.world.close()


@dataclass
class CellMasks:
    """Robot and tracker state at each sampled pose.

    :param reachable: ``(M,)`` an IK solution exists.
    :param collision_free: ``(M,)`` no contact (False where unreachable).
    :param tracked: ``(M,)`` the tracker sees enough targets (False where unreachable).
    :param visible_targets: ``(M,)`` targets seen.
    :param reasons: per sample: '' or why it fails (IK reason, contact, tracker reason).
    :param joints: ``(M, 6)`` joints, rad (NaN where unreachable).
    """

    reachable: np.ndarray
    collision_free: np.ndarray
    tracked: np.ndarray
    visible_targets: np.ndarray
    reasons: List[str]
    joints: np.ndarray

    @property
    def robot_ok(self) -> np.ndarray:
        """``(M,)`` reachable and collision-free."""
        return self.reachable & self.collision_free

    @property
    def ok(self) -> np.ndarray:
        """``(M,)`` reachable, collision-free and tracked."""
        return self.robot_ok & self.tracked


def cell_masks(samples: ScanSamples, layout: Any, world: Any, tracker: Any, kin: Any,
               q_start: Optional[np.ndarray] = None, margin: float = 0.0,
               check_collision: bool = True) -> CellMasks:
    """Reach, collision and tracking at every sampled pose (IK continuous along the path).

    :param samples: poses along the scan moves.
    :param layout: cell layout.
    :param world: :class:`~.world.SimWorld` of the layout (robot, positioner, casing).
    :param tracker: :class:`~.tracker.TrackerModel`.
    :param kin: kinematics with ``inverse_nearest``.
    :param q_start: joints the IK starts from (default zeros), rad.
    :param margin: collision clearance, m (the executor's default is 0).
    :param check_collision: run the collision checks.
    :returns: :class:`CellMasks`.
    """
    from casescan_scanner_sim.core.executor import contact_bodies, tool0_in_base
    m = len(samples)
    reach = np.zeros(m, bool)
    free = np.zeros(m, bool)
    tracked = np.zeros(m, bool)
    nvis = np.zeros(m, int)
    reasons = [''] * m
    joints = np.full((m, 6), np.nan)
    q = np.zeros(6) if q_start is None else np.asarray(q_start, dtype=float)
    for k in range(m):
        res = kin.inverse_nearest(tool0_in_base(layout, samples.poses[k], samples.yaw[k]), q)
        if getattr(res, 'q', None) is None:
            reasons[k] = str(getattr(res, 'reason', '') or 'no IK solution')
            continue
        q = np.asarray(res.q, dtype=float)
        reach[k] = True
        joints[k] = q
        world.set_positioner_yaw(float(samples.yaw[k]))
        world.set_joints(q)
        contacts = world.check_collisions(margin) if check_collision else []
        free[k] = not contacts
        vis = tracker.visibility(world.scanner_pose(), world)
        tracked[k] = bool(vis.tracked)
        nvis[k] = vis.n_visible
        if contacts:
            reasons[k] = 'contact ' + contact_bodies(contacts[0])
        elif not vis.tracked:
            reasons[k] = vis.reason()
    return CellMasks(reach, free, tracked, nvis, reasons, joints)
