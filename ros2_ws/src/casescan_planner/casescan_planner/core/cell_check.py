"""The robot cell as a planning method sees it: the :class:`CellCheck` interface (ROS-free).

A planning method that places scanner poses for a real cell (method ``'optimized'``) needs
answers only the cell's models can give: can the robot reach a scanner pose (inverse
kinematics, joint limits), without contact (collision margin), while the tracker sees the
scanner (enough targets in view)? :class:`CellCheck` is that interface. The planner core
defines it and never implements it; a package with models of the cell does (the
simulator, ``casescan_scanner_sim.core.cell_check``) and registers a factory under the
entry-point group :data:`~casescan_planner.core.methods.CELL_CHECK_GROUP`; the planner
finds it there (:func:`~casescan_planner.core.methods.make_cell_check`).

Frames: scanner poses ``(4, 4)`` in the workpiece frame; ``yaw`` is the positioner's turn
about the workpiece z axis, rad; world azimuths about the workpiece axis, rad; m.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, List, Optional, Protocol, Tuple, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from casescan_planner.core.cell import CellIdentity
    from casescan_planner.core.plan import ScanPlan


@dataclass
class CellMasks:
    """Robot and tracker state at each of ``M`` scanner poses.

    :param reachable: ``(M,)`` an IK solution exists.
    :param collision_free: ``(M,)`` no contact (False where unreachable).
    :param tracked: ``(M,)`` the tracker sees enough targets (False where unreachable).
    :param visible_targets: ``(M,)`` targets seen.
    :param reasons: per pose: '' or why it fails (IK reason, contact, tracker reason).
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


@dataclass
class PlanVerification:
    """Outcome of :meth:`CellCheck.verify_plan`.

    :param ok: every sampled pose reachable and collision-free, tracked on the scan moves.
    :param failures: ``(plan pose index, reason)``, one per failing pose, in pose order.
    :param samples: poses sampled along the plan's motions.
    :param cell: name of the cell checked against.
    """

    ok: bool
    failures: List[Tuple[int, str]] = field(default_factory=list)
    samples: int = 0
    cell: str = ''


@runtime_checkable
class CellCheck(Protocol):
    """Questions a planning method may ask of a robot cell holding one casing.

    An implementation is built for one cell and one casing (its world holds the casing's
    mesh) and is closed with :meth:`close`.
    """

    #: name of the cell (for messages and plan notes)
    name: str
    #: identity (name + content hash) of the cell description the check was built from;
    #: :func:`~casescan_planner.core.plan.plan_scan` writes it into the plans of methods that
    #: need a cell (:attr:`ScanPlan.cell`), so the simulator can tell the cell they are for
    identity: 'CellIdentity'
    #: targets the tracker needs in view to track the scanner
    min_targets: int

    def workpiece_azimuth(self) -> float:
        """World azimuth of the workpiece x axis at positioner yaw 0, rad.

        A wall patch at workpiece azimuth ``a`` is presented at world azimuth
        ``workpiece_azimuth() + a + yaw``.
        """

    def masks(self, poses: np.ndarray, yaw: np.ndarray, margin: float = 0.0
              ) -> CellMasks:
        """Reach, contact and tracking along a sequence of poses (joints continuous).

        :param poses: ``(M, 4, 4)`` scanner poses, workpiece frame, in the order the robot
            moves through them (each IK solution nearest to the previous one).
        :param yaw: ``(M,)`` positioner yaw, rad.
        :param margin: collision clearance, m.
        :returns: the masks.
        """

    def pose_feasible(self, poses: np.ndarray, yaw: np.ndarray,
                      min_targets: Optional[int] = None) -> np.ndarray:
        """Whether some IK solution reaches each pose without contact, tracked.

        Each pose alone (any IK branch), contact at margin 0, and the tracker seeing at
        least ``min_targets`` targets with the robot in that solution.

        :param poses: ``(M, 4, 4)`` scanner poses, workpiece frame.
        :param yaw: ``(M,)`` positioner yaw, rad.
        :param min_targets: targets needed (default :attr:`min_targets`).
        :returns: ``(M,)`` bool.
        """

    def mount_equivalent(self, poses: np.ndarray, yaw: np.ndarray
                         ) -> Tuple[np.ndarray, np.ndarray]:
        """Poses turned 180 deg about their viewing axis where the robot holds them better.

        The laser field is symmetric under that turn, so both measure the same surface.

        :param poses: ``(M, 4, 4)`` scanner poses, workpiece frame.
        :param yaw: ``(M,)`` positioner yaw, rad.
        :returns: ``(poses (M, 4, 4), turned (M,) bool)``.
        """

    def verify_plan(self, plan: 'ScanPlan', step: float = 0.03) -> PlanVerification:
        """Check a plan along all its motions (scan and transit moves, positioner turns).

        :param plan: the plan (``positioner_yaw`` None = the cell's fixed yaw).
        :param step: spacing of the checked poses along the moves, m.
        :returns: the verification: robot reach and contact everywhere, tracking on every
            triggered scan move.
        """

    def program_duration(self, plan: 'ScanPlan') -> float:
        """Duration of the plan's robot program in this cell (speed profiles, turns), s."""

    def close(self) -> None:
        """Release the models (worlds, threads)."""
