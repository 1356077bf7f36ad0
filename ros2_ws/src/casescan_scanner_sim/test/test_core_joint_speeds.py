"""Unit tests of casescan_scanner_sim.core.joint_speeds (joint speed limits)."""
from types import SimpleNamespace

import numpy as np
import pytest

from casescan_planner.core.kinds import ADJUST, SCAN
from casescan_scanner_sim.core import motion as mo
from casescan_scanner_sim.core.joint_speeds import check_joint_speeds, speed_violations


def test_joint_speed_check_flags_fast_joint():
    # one 0.3 m scan move along x at 0.04 m/s, then an adjustment in place
    plan = SimpleNamespace(positions=np.array([[0.0, 0, 0], [0.3, 0, 0], [0.3, 0, 0]]),
                           quaternions=np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)),
                           kinds=np.array([SCAN, SCAN, ADJUST]),
                           trigger=np.array([False, True, False]), positioner_yaw=None,
                           speed=0.04, adjust_time=0.5)
    prog = mo.MotionProgram(plan)

    def joints_of(sample, q_prev):
        # a fake robot whose joint 0 is the x coordinate scaled by 100 rad/m
        q = np.zeros(6)
        q[0] = 100.0 * sample.pose[0, 3]
        return q

    limits = np.radians([110, 110, 110, 190, 150, 210])
    violations, vmax, missing = check_joint_speeds(prog, joints_of, limits, 60.0)
    assert not missing
    # 0.04 m/s * 100 = 4 rad/s > 1.92 rad/s during the scan move only
    assert violations and {v.joint for v in violations} == {0}
    assert {v.pose_index for v in violations} == {1}
    assert vmax[0] == pytest.approx(4.0, rel=0.02)


def test_speed_violations_name_sample_and_joint():
    speed = np.array([[0.1, 3.0, 0.0], [2.0, 0.5, 0.0]])
    rows = speed_violations(speed, [1.0, 1.0, 1.0], [0.5, 1.0], [7, 8])
    assert [(r.t, r.pose_index, r.joint, r.speed, r.limit) for r in rows] == [
        (0.5, 7, 1, 3.0, 1.0), (1.0, 8, 0, 2.0, 1.0)]
