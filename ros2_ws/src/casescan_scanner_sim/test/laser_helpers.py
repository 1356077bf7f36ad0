"""Helpers of the laser tests (poses of the paper plan)."""
import numpy as np

from casescan_planner.core.kinds import SCAN
from casescan_planner.core.plan import paper_options, plan_scan
from casescan_planner.core.scanner import ScannerModel


def ring_poses(casing, n):
    """The first ``n`` scan poses of the paper plan's first ring (workpiece frame)."""
    plan = plan_scan(casing, ScannerModel(), paper_options(4))
    sel = np.flatnonzero((plan.ring_index == 0) & (plan.kinds == SCAN))[:n]
    poses = np.tile(np.eye(4), (len(sel), 1, 1))
    poses[:, :3, :3] = plan.rotations[sel]
    poses[:, :3, 3] = plan.positions[sel]
    return poses
