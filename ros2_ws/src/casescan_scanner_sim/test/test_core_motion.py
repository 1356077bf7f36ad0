"""Unit tests of casescan_scanner_sim.core.motion (robot program timing)."""
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import pytest

from casescan_planner.core import transforms as tf
from casescan_planner.core.kinds import ADJUST, APPROACH, RETREAT, SCAN
from casescan_scanner_sim.core import motion as mo


@dataclass
class _Plan:
    """Minimal core-plan-like object (the fields the motion program reads)."""

    positions: np.ndarray
    quaternions: np.ndarray
    kinds: np.ndarray
    trigger: np.ndarray
    positioner_yaw: Optional[np.ndarray] = None
    speed: float = 0.04
    adjust_time: float = 0.5


def _square_plan(side: float = 0.3, yaw: Optional[list] = None) -> _Plan:
    """Approach, then 4 scan moves of ``side`` m around a square with adjustments between."""
    pos = [[0.0, -0.2, 0.0]]
    quat = [[0.0, 0.0, 0.0, 1.0]]
    kinds = [APPROACH]
    corners = [[0.0, 0.0, 0.0], [side, 0.0, 0.0], [side, side, 0.0], [0.0, side, 0.0],
               [0.0, 0.0, 0.0]]
    pos.append(corners[0])
    quat.append([0.0, 0.0, 0.0, 1.0])
    kinds.append(APPROACH)
    for k in range(1, 5):
        yaw_q = tf.quat_from_axis_angle([0, 0, 1], (k - 1) * math.pi / 2)
        pos.append(corners[k])
        quat.append(yaw_q)
        kinds.append(SCAN)
        if k < 4:
            pos.append(corners[k])
            quat.append(tf.quat_from_axis_angle([0, 0, 1], k * math.pi / 2))
            kinds.append(ADJUST)
    pos.append([0.0, 0.0, 0.1])
    quat.append(quat[-1])
    kinds.append(RETREAT)
    kinds = np.array(kinds, dtype=np.uint8)
    return _Plan(np.array(pos), np.array(quat), kinds, kinds == SCAN,
                 None if yaw is None else np.array(yaw))


def test_trapezoid_duration_known_values():
    # cruise reached: L/v + v/a
    assert mo.trapezoid_duration(0.3, 0.04, 0.5) == pytest.approx(0.3 / 0.04 + 0.04 / 0.5)
    # triangular: 2 sqrt(L/a)
    assert mo.trapezoid_duration(0.001, 0.04, 0.5) == pytest.approx(2 * math.sqrt(0.002))
    assert mo.trapezoid_duration(0.0, 0.04, 0.5) == 0.0
    assert mo.trapezoid_duration(1.0, 0.5, math.inf) == pytest.approx(2.0)


@pytest.mark.parametrize('length', [0.3, 0.0032, 0.001])
def test_trapezoid_position_limits(length):
    v, a = 0.04, 0.5
    total = mo.trapezoid_duration(length, v, a)
    t = np.linspace(0.0, total, 2001)
    s = np.array([mo.trapezoid_position(x, length, v, a) for x in t])
    assert s[0] == pytest.approx(0.0)
    assert s[-1] == pytest.approx(length)
    assert np.all(np.diff(s) >= -1e-15)
    vel = np.diff(s) / np.diff(t)
    acc = np.diff(vel) / np.diff(t)[1:]
    assert vel.max() <= v * (1 + 1e-6)
    assert np.abs(acc).max() <= a * 1.02


def test_program_durations_per_kind():
    plan = _square_plan(0.3)
    prog = mo.MotionProgram(plan)
    v, a = plan.speed, mo.DEFAULT_ACCEL
    per_kind = prog.kind_durations()
    assert per_kind['scan'] == pytest.approx(4 * (0.3 / v + v / a))
    assert per_kind['adjust'] == pytest.approx(3 * plan.adjust_time)
    # first segment: the robot is already at pose 0
    assert prog.segments[0].duration == 0.0
    vt = mo.DEFAULT_TRANSIT_SPEED
    assert per_kind['approach'] == pytest.approx(mo.trapezoid_duration(0.2, vt, a))
    assert per_kind['retreat'] == pytest.approx(mo.trapezoid_duration(0.1, vt, a))
    assert prog.duration == pytest.approx(sum(per_kind.values()))
    assert prog.path_length == pytest.approx(0.2 + 4 * 0.3 + 0.1)


def test_sample_follows_path_and_trigger():
    plan = _square_plan(0.3)
    prog = mo.MotionProgram(plan)
    scan = next(s for s in prog.segments if s.kind == SCAN)
    mid = 0.5 * (scan.t_start + scan.t_end)
    smp = prog.sample(mid)
    assert smp.kind == SCAN and smp.trigger
    assert smp.pose[:3, 3] == pytest.approx([0.15, 0.0, 0.0], abs=1e-9)
    assert smp.progress == pytest.approx((0.2 + 0.15) / prog.path_length)
    adj = next(s for s in prog.segments if s.kind == ADJUST)
    smp = prog.sample(0.5 * (adj.t_start + adj.t_end))
    assert smp.kind == ADJUST and not smp.trigger
    # in place, half-way through the 90 deg turn
    assert smp.pose[:3, 3] == pytest.approx([0.3, 0.0, 0.0], abs=1e-12)
    q = tf.quat_from_matrix(smp.pose[:3, :3])
    assert float(tf.quat_angle_between(q, [0, 0, 0, 1])) == pytest.approx(math.pi / 4)
    end = prog.sample(prog.duration + 5.0)
    assert end.finished and end.pose[:3, 3] == pytest.approx([0.0, 0.0, 0.1])
    assert end.segment == len(prog.segments) - 1


def test_scan_speed_and_accel_limits_in_samples():
    plan = _square_plan(0.3)
    prog = mo.MotionProgram(plan)
    t = prog.times(240.0)
    p = np.array([prog.sample(x).pose[:3, 3] for x in t])
    kinds = np.array([prog.sample(x).kind for x in t])
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)
    scan = (kinds[1:] == SCAN) & (kinds[:-1] == SCAN)
    assert v[scan].max() == pytest.approx(plan.speed, rel=1e-3)
    assert v.max() <= mo.DEFAULT_TRANSIT_SPEED * (1 + 1e-6)


def test_start_index_resumes_from_previous_pose():
    plan = _square_plan(0.3)
    full = mo.MotionProgram(plan)
    k = 4
    part = mo.MotionProgram(plan, start_index=k)
    assert part.segments[0].pose_index == k
    assert part.segments[0].p0 == pytest.approx(plan.positions[k - 1])
    tail = sum(s.duration for s in full.segments if s.pose_index >= k)
    assert part.duration == pytest.approx(tail)
    with pytest.raises(mo.MotionError, match='out of range'):
        mo.MotionProgram(plan, start_index=len(plan.kinds))


def test_positioner_turn_inserted_with_trigger_low():
    # a yaw change in front of a scan move (pose 4) gets a positioner segment of its own
    n = len(_square_plan().kinds)
    assert _square_plan().kinds[4] == SCAN
    yaw = [0.0] * 4 + [0.5] * (n - 4)
    prog = mo.MotionProgram(_square_plan(yaw=yaw))
    turns = [s for s in prog.segments if s.kind == mo.KIND_POSITIONER]
    assert len(turns) == 1 and not turns[0].trigger
    assert turns[0].pose_index == 4
    assert turns[0].duration == pytest.approx(mo.trapezoid_duration(
        0.5, mo.DEFAULT_POSITIONER_SPEED, mo.DEFAULT_POSITIONER_ACCEL))
    smp = prog.sample(0.5 * (turns[0].t_start + turns[0].t_end))
    assert 0.0 < smp.yaw < 0.5
    assert smp.pose[:3, 3] == pytest.approx(turns[0].p0)
    # the scan move itself does not turn the table
    scan = prog.segments[turns[0].index + 1]
    assert scan.kind == SCAN and scan.yaw0 == scan.yaw1 == 0.5


def test_positioner_turns_during_adjustment_not_during_scan():
    # a yaw change in front of a posture adjustment (pose 5) turns the table during it
    base = _square_plan()
    n = len(base.kinds)
    assert base.kinds[5] == ADJUST
    small = math.radians(6.0)
    prog = mo.MotionProgram(_square_plan(yaw=[0.0] * 5 + [small] * (n - 5)))
    assert not [s for s in prog.segments if s.kind == mo.KIND_POSITIONER]
    adj = [s for s in prog.segments if s.pose_index == 5][0]
    assert adj.kind == ADJUST and (adj.yaw0, adj.yaw1) == (0.0, small)
    # a 6 deg index fits into the 0.5 s adjustment: the program keeps the paper's timing
    assert adj.duration == pytest.approx(base.adjust_time)
    assert prog.duration == pytest.approx(mo.MotionProgram(base).duration)
    mid = prog.sample(0.5 * (adj.t_start + adj.t_end))
    assert 0.0 < mid.yaw < small
    assert prog.sample(adj.t_end).yaw == pytest.approx(small)
    for seg in prog.segments:
        if seg.kind == SCAN:
            assert seg.yaw0 == seg.yaw1
    # a large turn stretches the adjustment to the positioner's own profile
    big = mo.MotionProgram(_square_plan(yaw=[0.0] * 5 + [1.0] * (n - 5)))
    adj = [s for s in big.segments if s.pose_index == 5][0]
    assert adj.duration == pytest.approx(mo.trapezoid_duration(
        1.0, mo.DEFAULT_POSITIONER_SPEED, mo.DEFAULT_POSITIONER_ACCEL))


def test_sample_many_matches_sample_and_arc_moves():
    plan = _square_plan()
    plan.arc = np.zeros(len(plan.kinds))
    plan.arc[-1] = math.pi / 2
    prog = mo.MotionProgram(plan)
    t = np.linspace(0.0, prog.duration, 257)
    batch = prog.sample_many(t)
    for k in range(0, 257, 16):
        one = prog.sample(t[k])
        assert one.segment == batch.segment[k] and one.pose_index == batch.pose_index[k]
        np.testing.assert_allclose(one.pose, batch.pose[k], atol=1e-12)
    last = prog.segments[-1]
    assert last.arc == math.pi / 2
    # the arc move turns about the workpiece z axis and ends at the planned pose
    end = prog.sample(prog.duration).pose
    np.testing.assert_allclose(end[:3, 3], plan.positions[-1], atol=1e-9)
    mid = prog.sample(0.5 * (last.t_start + last.t_end)).pose
    assert abs(mid[2, 3] - 0.05) < 0.05 and last.length > 0.0


@pytest.mark.parametrize('change, match', [
    (dict(positions=np.zeros((3, 2))), 'shape'),
    (dict(kinds=np.array([0, 9, 0])), 'unknown segment kind'),
    (dict(speed=0.0), 'speed'),
    (dict(positions=np.full((3, 3), np.nan)), 'NaN'),
])
def test_bad_plans_rejected(change, match):
    base = dict(positions=np.zeros((3, 3)), quaternions=np.tile([0, 0, 0, 1.0], (3, 1)),
                kinds=np.zeros(3, dtype=np.uint8), trigger=np.ones(3, bool))
    base.update(change)
    with pytest.raises(mo.MotionError, match=match):
        mo.MotionProgram(_Plan(**base))


def test_paper_plan_duration_close_to_eq18():
    from casescan_planner.core.casing import paper_casing
    from casescan_planner.core.plan import plan_scan
    from casescan_planner.core.scanner import paper_scanner

    plan = plan_scan(paper_casing(), paper_scanner())
    prog = mo.MotionProgram(plan)
    per_kind = prog.kind_durations()
    n_scan = int(np.count_nonzero(plan.kinds == SCAN))
    # scan moves: L / v plus one v / a ramp per move (trapezoid), exactly
    assert per_kind['scan'] == pytest.approx(plan.scan_length / plan.speed
                                             + n_scan * plan.speed / mo.DEFAULT_ACCEL)
    assert per_kind['adjust'] == pytest.approx(
        np.count_nonzero(plan.kinds == ADJUST) * plan.adjust_time)
    # whole program vs the paper's T = Q / v + N t: ramps add, faster rises save
    assert prog.duration == pytest.approx(plan.estimated_duration, rel=0.04)
    assert prog.duration == pytest.approx(464.375, rel=0.04)
