"""The simulated cell's answers for scanner poses: the planner's ``CellCheck`` (ROS-free).

:class:`SimCellCheck` implements :class:`casescan_planner.core.cell_check.CellCheck` with
the simulator's models of a cell and a casing, built once: the PyBullet world (robot,
positioner, fixture, casing mesh at 10 mm, tracker body), the optical tracker and the
robot's closed-form inverse kinematics. It answers whether the robot reaches scanner
poses with joints continuous along the path (IK nearest to the previous joints, as the
executor does) or with any IK branch, without contact, and whether the tracker then
sees the scanner; it verifies whole plans along their motions (:mod:`.plan_samples`) and
times their robot programs (:mod:`.motion`).

The planner finds it through the entry point ``simulator`` of the group
``casescan_planner.cell_checks`` (``setup.py``): :func:`make_cell_check`.

Frames: poses in the workpiece frame, the cell in the world frame; m, rad.
"""
from __future__ import annotations

import math
from typing import Any, List, Optional, Tuple

import numpy as np

from casescan_planner.core.cell import CellLayout, default_cell
from casescan_planner.core.cell_check import CellMasks, PlanVerification
from casescan_scanner_sim.core.motion import cell_motion, program_duration
from casescan_scanner_sim.core.plan_samples import motion_samples, plan_yaw
from casescan_scanner_sim.core.reach import mount_equivalent_poses


class SimCellCheck:
    """Cell check of the simulated cell holding one casing (see the module docstring).

    :param casing: casing (its mesh at 10 mm for the collision world).
    :param layout: the cell description (default
        :func:`casescan_planner.core.cell.default_cell`).
    :param name: name of the cell in messages (default the description's name).
    """

    def __init__(self, casing: Any, layout: Optional[CellLayout] = None,
                 name: str = '') -> None:
        """Build the PyBullet world, the tracker and the kinematics."""
        from casescan_scanner_sim.core.kinematics import OPWKinematics
        from casescan_scanner_sim.core.tracker import TrackerModel
        from casescan_scanner_sim.core.world import SimWorld
        mesh = casing.mesh(0.01)
        self.layout = layout if layout is not None else default_cell()
        self.name = name or self.layout.name
        self.identity = self.layout.identity
        self.world = SimWorld(self.layout, mesh)
        self.tracker = TrackerModel.from_cell(self.layout)
        self.kin = OPWKinematics()
        self.min_targets = int(self.tracker.min_targets)

    def close(self) -> None:
        """Release the world."""
        self.world.close()

    def workpiece_azimuth(self) -> float:
        """World azimuth of the workpiece x axis at positioner yaw 0, rad."""
        W0 = self.layout.world_from_workpiece(0.0)
        return math.atan2(W0[1, 0], W0[0, 0])

    def masks(self, poses: np.ndarray, yaw: np.ndarray, margin: float = 0.0, *,
              q_start: Optional[np.ndarray] = None, check_collision: bool = True
              ) -> CellMasks:
        """Reach, collision and tracking along a sequence of poses (IK continuous).

        :param poses: ``(M, 4, 4)`` scanner poses, workpiece frame, in path order.
        :param yaw: ``(M,)`` positioner yaw, rad.
        :param margin: collision clearance, m (the executor's default is 0).
        :param q_start: joints the IK starts from (default zeros), rad.
        :param check_collision: run the collision checks.
        :returns: the masks.
        """
        from casescan_scanner_sim.core.executor import contact_bodies, tool0_in_base
        layout, world, tracker, kin = self.layout, self.world, self.tracker, self.kin
        m = len(poses)
        reach = np.zeros(m, bool)
        free = np.zeros(m, bool)
        tracked = np.zeros(m, bool)
        nvis = np.zeros(m, int)
        reasons = [''] * m
        joints = np.full((m, 6), np.nan)
        q = np.zeros(6) if q_start is None else np.asarray(q_start, dtype=float)
        for k in range(m):
            res = kin.inverse_nearest(tool0_in_base(layout, poses[k], yaw[k]), q)
            if getattr(res, 'q', None) is None:
                reasons[k] = str(getattr(res, 'reason', '') or 'no IK solution')
                continue
            q = np.asarray(res.q, dtype=float)
            reach[k] = True
            joints[k] = q
            world.set_positioner_yaw(float(yaw[k]))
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

    def pose_feasible(self, poses: np.ndarray, yaw: np.ndarray,
                      min_targets: Optional[int] = None) -> np.ndarray:
        """Whether some IK solution reaches each pose without contact, tracked.

        :param poses: ``(M, 4, 4)`` scanner poses, workpiece frame.
        :param yaw: ``(M,)`` positioner yaw, rad.
        :param min_targets: targets the tracker must see (default :attr:`min_targets`).
        :returns: ``(M,)`` bool.
        """
        from casescan_scanner_sim.core.executor import tool0_in_base
        need = self.min_targets if min_targets is None else int(min_targets)
        world, tracker = self.world, self.tracker
        out = np.zeros(len(poses), dtype=bool)
        for k in range(len(poses)):
            for q in self.kin.inverse(tool0_in_base(self.layout, poses[k], yaw[k])):
                world.set_positioner_yaw(float(yaw[k]))
                world.set_joints(q)
                if world.check_collisions(0.0):
                    continue
                if tracker.visibility(world.scanner_pose(), world).n_visible >= need:
                    out[k] = True
                    break
        return out

    def mount_equivalent(self, poses: np.ndarray, yaw: np.ndarray
                         ) -> Tuple[np.ndarray, np.ndarray]:
        """Turn poses by 180 deg about z where the flange then sits higher.

        :func:`~.reach.mount_equivalent_poses` in this cell.

        :param poses: ``(M, 4, 4)`` scanner poses, workpiece frame.
        :param yaw: ``(M,)`` positioner yaw, rad.
        :returns: ``(poses, turned)``.
        """
        return mount_equivalent_poses(poses, self.layout, yaw)

    def verify_plan(self, plan: Any, step: float = 0.03) -> PlanVerification:
        """Check a plan along all its motions: reach and contacts, tracking on scan moves.

        :param plan: core scan plan (``positioner_yaw`` None = the layout's fixed yaw).
        :param step: sample spacing along the moves, m.
        :returns: the verification; ``failures`` has one ``(pose index, reason)`` per
            failing plan pose.
        """
        samples, is_scan = motion_samples(plan, plan_yaw(plan, self.layout, 'plan'), step)
        masks = self.masks(samples.poses, samples.yaw)
        bad = ~masks.robot_ok | (is_scan & ~masks.tracked)
        failures: List[Tuple[int, str]] = []
        seen = set()
        for k in np.flatnonzero(bad):
            i = int(samples.pose_index[k])
            if i not in seen:
                seen.add(i)
                failures.append((i, masks.reasons[k] or 'untracked'))
        return PlanVerification(not failures, failures, len(samples), self.name)

    def program_duration(self, plan: Any) -> float:
        """Duration of the plan's robot program with the cell's turntable limits, s."""
        return program_duration(plan, cell_motion(self.layout))


def make_cell_check(casing: Any, cell: Optional[CellLayout] = None) -> SimCellCheck:
    """Entry point of ``casescan_planner.cell_checks``: the simulated cell for a casing.

    :param casing: the casing.
    :param cell: the cell description: a :class:`casescan_planner.core.cell.CellLayout`
        (None = the default cell; a cell file is read with ``load_cell``).
    :returns: the cell check (the caller closes it).
    :raises CellError: when ``cell`` is not a cell layout.
    """
    from casescan_planner.errors import CellError
    if cell is not None and not isinstance(cell, CellLayout):
        raise CellError(f'the simulator cell check takes a CellLayout (or None for the '
                        f'default cell), got {type(cell).__name__}')
    return SimCellCheck(casing, cell)
