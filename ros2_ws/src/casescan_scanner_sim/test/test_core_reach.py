"""Reachability of the paper's plan in the default cell, and the checker's diagnostics."""
import math

import numpy as np
import pytest

from casescan_planner.core import transforms as tf
from casescan_planner.core.casing import paper_casing
from casescan_planner.core.kinds import APPROACH, RETREAT
from casescan_planner.core.plan import paper_options, plan_scan
from casescan_planner.core.scanner import ScannerModel
from casescan_planner.core.cell import default_cell, positioner_yaw_facing
from casescan_scanner_sim.core.reach import (check_reachability, mount_equivalent_poses,
                                             paper_like_rings)
from casescan_scanner_sim.core.world import SimWorld
from casescan_scanner_sim.errors import ReachError


@pytest.fixture(scope='module')
def casing():
    return paper_casing(with_features=True)


@pytest.fixture(scope='module')
def world(casing):
    with SimWorld(default_cell(), casing.mesh(spacing=0.01)) as w:
        yield w


@pytest.fixture(scope='module')
def plan(casing):
    return plan_scan(casing, ScannerModel(), paper_options(4, surfaces='both'))


def plan_poses(plan):
    return tf.pose_matrix(plan.positions, plan.quaternions)


def test_paper_plan_reachable_and_collision_free_with_turntable(world, plan):
    lay = world.layout
    P = plan_poses(plan)
    yaw = positioner_yaw_facing(P, lay)
    rep = check_reachability(P, lay, positioner_yaw=yaw, world=world)
    assert not rep.unreachable, rep.summary()
    assert not rep.collisions, rep.summary()
    assert not rep.motion_failures, rep.summary()
    # Only the outer -> inner transfer reconfigures the arm (a large but planned move).
    transfer = {i for i, k in enumerate(plan.kinds) if k in (APPROACH, RETREAT)}
    assert set(rep.joint_jumps) <= transfer, rep.summary()
    assert rep.checked_points > len(P)
    # Every pose's tool0 target reproduces the planned scanner pose through the cell.
    W = lay.world_from_workpiece_batch(rep.yaw)
    fk = lay.robot_base[None] @ world.kin.forward(rep.q) @ lay.scanner_mount[None]
    np.testing.assert_allclose(fk, W @ rep.poses_used, atol=1e-9)
    # The poses used measure the same surface: same position and viewing axis.
    np.testing.assert_allclose(rep.poses_used[:, :3, 2:], P[:, :3, 2:], atol=1e-12)
    # The inner rings (planner: counter-clockwise, scanner y up) are the turned ones.
    inner = np.array([plan.rings[r].surface == 'inner' for r in plan.ring_index])
    assert set(rep.flipped) == set(np.nonzero(inner)[0].tolist())
    assert not rep.flange_below


def test_without_turntable_far_side_is_named(world, plan):
    lay = world.layout
    P = plan_poses(plan)
    outer = np.array([plan.rings[r].surface == 'outer' for r in plan.ring_index])
    rep = check_reachability(P[outer], lay, positioner_yaw=None, world=world,
                             interpolate=False)
    assert rep.unreachable
    reasons = {r for _, r in rep.unreachable}
    assert reasons == {'out of reach'}, rep.summary()
    idx = np.array([i for i, _ in rep.unreachable])
    # The unreachable poses are the ones on the far side of the casing from the robot.
    W = lay.world_from_workpiece(0.0)
    pos = (W @ P[outer][idx])[:, :3, 3]
    robot = lay.robot_base[:3, 3]
    d_far = np.linalg.norm(pos[:, :2] - robot[:2], axis=1)
    assert d_far.min() > np.hypot(*(W[:2, 3] - robot[:2]))
    assert 'out of reach' in rep.summary()


def test_collision_along_a_move_through_the_wall(world):
    lay = world.layout
    rp = paper_like_rings('outer', points_per_move=2, azimuth_range=(-0.01, 0.01))
    P0 = rp.poses[0].copy()
    # Move the scanner straight into the wall: from 0.30 m to -0.10 m standoff.
    P1 = P0.copy()
    P1[:3, 3] = P0[:3, 3] + 0.40 * P0[:3, 2]
    yaw = positioner_yaw_facing(np.stack([P0, P1]), lay)
    rep = check_reachability(np.stack([P0, P1]), lay, positioner_yaw=yaw, world=world)
    assert not rep.unreachable
    assert rep.collision_indices() == [1]
    assert any(c.body_b == 'casing' and c.link_a == 'scanner' for _, c in rep.collisions)
    # Without interpolation the end pose alone is checked: still caught (scanner in wall).
    rep2 = check_reachability(np.stack([P0, P1]), lay, positioner_yaw=yaw, world=world,
                              interpolate=False)
    assert rep2.collision_indices() == [1]


def test_unreachable_reasons_and_jumps_by_index(world):
    lay = world.layout
    rp = paper_like_rings('outer', points_per_move=2, azimuth_range=(-0.01, 0.01))
    good = rp.poses[0]
    far = good.copy()
    far[:3, 3] += (5.0, 0.0, 0.0)
    # A pose seen from the robot's far side: reached by turning joint 1 by ~90 deg.
    turned = good.copy()
    Rz = np.eye(4)
    Rz[:3, :3] = tf.rot_z(math.pi / 2.0)
    turned = Rz @ good
    poses = np.stack([good, far, turned, good])
    rep = check_reachability(poses, lay, positioner_yaw=[math.pi, math.pi, math.pi, None],
                             world=world, interpolate=False)
    # Pose 3 has yaw None = 0: its patch is on the far side, out of reach.
    assert rep.unreachable == [(1, 'out of reach'), (3, 'out of reach')]
    assert np.isnan(rep.q[1]).all() and not np.isnan(rep.q[0]).any()
    assert 2 in rep.joint_jumps
    assert not rep.ok and '2 unreachable' in rep.summary()


def test_flange_below_hint_without_flip(world, plan):
    lay = world.layout
    P = plan_poses(plan)
    inner = np.array([plan.rings[r].surface == 'inner' for r in plan.ring_index])
    sel = np.nonzero(inner)[0][:40]
    yaw = positioner_yaw_facing(P[sel], lay)
    rep = check_reachability(P[sel], lay, positioner_yaw=yaw, world=world,
                             allow_view_flip=False, interpolate=False)
    assert rep.flange_below and not rep.flipped
    assert not rep.ok
    same, flip = mount_equivalent_poses(P[sel], lay, yaw)
    assert flip.all()
    np.testing.assert_allclose(same[:, :3, 0], -P[sel][:, :3, 0], atol=1e-12)


def test_ik_only_mode_and_bad_input(world):
    lay = world.layout
    rp = paper_like_rings('outer', points_per_move=3, azimuth_range=(-0.2, 0.2))
    yaw = positioner_yaw_facing(rp.poses, lay, rp.segment)
    rep = check_reachability(rp.poses, lay, positioner_yaw=yaw, check_collision=False)
    assert not rep.unreachable and not rep.collisions and rep.checked_points == 0
    with pytest.raises(ReachError):
        check_reachability(np.zeros((0, 4, 4)), lay)
    with pytest.raises(ReachError):
        check_reachability(rp.poses, lay, positioner_yaw=[0.0])
    with pytest.raises(ReachError):
        paper_like_rings('sideways')
