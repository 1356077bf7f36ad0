"""Tests of the PyBullet cell world: bodies, poses, collisions, rays, rendering."""
import math

import numpy as np
import pytest
import trimesh
from PIL import Image

from casescan_planner.core import transforms as tf
from casescan_planner.core.casing import paper_casing
from casescan_planner.core.cell import (CellLayout, default_cell, look_at, pose6_matrix,
                                        positioner_yaw_facing)
from casescan_scanner_sim.core.robot_model import angled_mount
from casescan_scanner_sim.core import world as world_mod
from casescan_scanner_sim.core.world import (RAY_CHUNK, SimWorld, decimate_mesh,
                                             fit_collision_mesh)
from casescan_planner.errors import CellError
from casescan_scanner_sim.errors import WorldError


@pytest.fixture(scope='module')
def mesh():
    return paper_casing(with_features=True).mesh(spacing=0.01)


@pytest.fixture(scope='module')
def world(mesh):
    with SimWorld(default_cell(), mesh) as w:
        yield w


def test_bodies_and_home_pose_is_free(world):
    names = set(world.body_names.values())
    assert names == {'robot', 'casing', 'positioner', 'turntable', 'floor', 'tracker'}
    world.set_positioner_yaw(0.0)
    world.set_joints(np.zeros(6))
    assert world.check_collisions() == []
    assert world.client.getNumBodies() == 6


def test_scanner_pose_matches_bullet_link(world):
    rng = np.random.default_rng(11)
    for _ in range(20):
        q = rng.uniform(-1.0, 1.0, 6)
        world.set_joints(q)
        fk = world.scanner_pose()
        bullet = world.link_pose('scanner')
        np.testing.assert_allclose(fk, bullet, atol=2e-6)
        np.testing.assert_allclose(world.scanner_pose(q), fk, atol=0.0)
    world.set_joints(np.zeros(6))


def test_positioner_yaw_moves_casing_and_turntable(world):
    lay = world.layout
    for yaw in (0.0, 0.7, -2.5):
        world.set_positioner_yaw(yaw)
        pos, quat = world.client.getBasePositionAndOrientation(world.body_id('casing'))
        np.testing.assert_allclose(tf.pose_matrix(pos, quat), lay.world_from_workpiece(yaw),
                                   atol=1e-6)
        pos, quat = world.client.getBasePositionAndOrientation(world.body_id('turntable'))
        np.testing.assert_allclose(tf.pose_matrix(pos, quat), lay.turntable_top(yaw),
                                   atol=1e-6)
    world.set_positioner_yaw(0.0)


def test_casing_inside_robot_fires_collision(mesh):
    # Lift the casing onto the arm: at q = 0 its wall cuts the elbow housing and the wrist.
    lay = default_cell()
    base = np.eye(4)
    base[:3, 3] = (-1.15, 0.0, 0.0)
    moved = lay.with_changes(positioner_base=base, positioner_top_height=1.70)
    with SimWorld(moved, mesh) as w:
        w.set_joints(np.zeros(6))
        contacts = w.check_collisions()
        hits = {(c.link_a, c.body_b) for c in contacts}
        assert {('link_3', 'casing'), ('link_5', 'casing')} <= hits
        c = next(c for c in contacts if c.body_b == 'casing')
        assert c.body_a == 'robot' and c.distance < 0.0 and c.point.shape == (3,)
    # The same robot pose in the default cell is free.
    with SimWorld(lay, mesh) as w:
        assert not any(c.body_b == 'casing' for c in w.check_collisions())


def test_margin_and_self_collision(world):
    world.set_joints(np.zeros(6))
    assert world.check_collisions(margin=0.0) == []
    # Folding the wrist fully back brings the scanner against the forearm.
    world.set_joints(np.radians([0.0, 0.0, 0.0, 0.0, 130.0, 0.0]))
    self_hits = [c for c in world.check_collisions() if c.body_b == 'robot']
    assert self_hits, 'scanner folded onto the forearm must be a self-collision'
    assert all(c.link_b for c in self_hits)
    assert world.check_collisions(self_collision=False) == [] or all(
        c.body_b != 'robot' for c in world.check_collisions(self_collision=False))
    # Pointing the arm down to the floor hits the floor.
    world.set_joints(np.radians([0.0, 80.0, 10.0, 0.0, 0.0, 0.0]))
    assert any(c.body_b == 'floor' for c in world.check_collisions())
    world.set_joints(np.zeros(6))
    with pytest.raises(WorldError):
        world.check_collisions(margin=-1.0)


def test_ray_test_hits_casing_only_when_crossing(world):
    world.set_joints(np.zeros(6))
    world.set_positioner_yaw(0.0)
    W = world.world_from_workpiece()
    z = W[2, 3] + 0.30
    # Crossing the far wall (x > 0, away from the robot): hits the casing.
    starts = np.array([[0.0, 0.0, z], [0.0, 0.0, z], [0.0, 0.0, z + 0.5], [0.2, 0.0, z]])
    ends = np.array([[1.5, 0.0, z], [0.0, 1.5, z], [1.5, 0.0, z + 0.5], [-0.2, 0.0, z]])
    hit, body = world.ray_test(starts, ends)
    assert hit.tolist() == [True, True, False, False]
    assert body.tolist() == ['casing', 'casing', '', '']
    hit, body, link, frac, point = world.ray_test(starts[:1], ends[:1], details=True)
    r_hit = np.hypot(point[0, 0] - W[0, 3], point[0, 1] - W[1, 3])
    assert 0.45 < r_hit < 0.47   # the inner wall at 0.30 m height (features only outside)
    assert 0.0 < frac[0] < 1.0 and link[0] == ''


def test_ray_batches_beyond_bullet_limit(world):
    n = 2 * RAY_CHUNK + 1500          # > 16,384: crosses Bullet's per-call limit
    W = world.world_from_workpiece()
    ang = np.linspace(-0.6, 0.6, n)
    z = W[2, 3] + 0.3
    starts = np.tile([W[0, 3], W[1, 3], z], (n, 1))
    ends = np.stack([W[0, 3] + 2.0 * np.cos(ang), W[1, 3] + 2.0 * np.sin(ang),
                     np.full(n, z)], axis=1)
    hit, body = world.ray_test(starts, ends)
    assert hit.all() and set(body.tolist()) == {'casing'}
    with pytest.raises(WorldError):
        world.ray_test(np.zeros((3, 3)), np.zeros((2, 3)))


def test_robot_ray_hit_names_link(world):
    world.set_joints(np.zeros(6))
    p = world.link_pose('link_2')[:3, 3] + np.array([0.0, 0.0, 0.5])
    hit, body, link, _, _ = world.ray_test(p[None] + [[0.0, -1.0, 0.0]],
                                           p[None] + [[0.0, 1.0, 0.0]], details=True)
    assert hit[0] and body[0] == 'robot' and link[0] == 'link_2'


def test_render_png(world, tmp_path):
    out = tmp_path / 'cell.png'
    world.render_png(str(out), width=320, height=240)
    img = np.asarray(Image.open(out))
    assert img.shape[:2] == (240, 320)
    assert img[..., :3].std() > 10.0
    W = world.world_from_workpiece()
    ring = np.array([[W[0, 3] + 0.75 * math.cos(a), W[1, 3] + 0.75 * math.sin(a), W[2, 3] + 0.3]
                     for a in np.linspace(0, 2 * math.pi, 40)])
    plain = world.render(320, 240)
    with_path = world.render(320, 240, path_points=ring)
    changed = np.any(plain != with_path, axis=2)
    assert changed.sum() > 100
    with pytest.raises(WorldError):
        world.render(8, 8)


def test_decimate_mesh(mesh):
    dec = decimate_mesh(mesh, 0.03)
    assert 0 < len(dec.faces) < len(mesh.faces) / 4
    np.testing.assert_allclose(dec.bounds, mesh.bounds, atol=0.03)
    with pytest.raises(WorldError):
        decimate_mesh(mesh, 0.0)
    with SimWorld(default_cell(), mesh, collision_spacing=0.03) as w:
        assert w.check_collisions() == []


def test_large_mesh_gets_a_decimated_collision_copy(monkeypatch):
    # PyBullet refuses casing meshes above ~150k-180k faces; beyond the budget the world
    # decimates its collision copy (the laser keeps the full mesh). A small budget stands
    # in for the real one so the test stays fast.
    mesh = paper_casing(with_features=True).mesh(spacing=0.006)
    budget = len(mesh.faces) // 2
    monkeypatch.setattr(world_mod, 'MAX_COLLISION_FACES', budget)
    lay = default_cell()
    with SimWorld(lay, mesh) as w:
        assert w.collision_spacing is not None
        assert w.collision_spacing * math.sqrt(3) / 2 <= lay.clearance / 2
        assert 0 < len(w._collision_mesh.faces) <= budget
        w.set_joints(np.zeros(6))
        assert w.check_collisions() == []
    base = np.eye(4)
    base[:3, 3] = (-1.15, 0.0, 0.0)
    moved = lay.with_changes(positioner_base=base, positioner_top_height=1.70)
    with SimWorld(moved, mesh) as w:
        w.set_joints(np.zeros(6))
        assert any(c.body_b == 'casing' for c in w.check_collisions())
    with SimWorld(lay, paper_casing(with_features=False).mesh(0.05)) as w:
        assert w.collision_spacing is None            # small meshes are used as they are
    with pytest.raises(WorldError, match='cannot be decimated'):
        fit_collision_mesh(mesh, 10, 0.001)


def test_custom_mount_builds_its_own_urdf(mesh):
    lay = default_cell().with_changes(scanner_mount=angled_mount(math.radians(45.0)))
    with SimWorld(lay, mesh) as w:
        w.set_joints(np.radians([0.0, 10.0, -10.0, 0.0, 45.0, 0.0]))
        np.testing.assert_allclose(w.scanner_pose(), w.link_pose('scanner'), atol=2e-6)


def test_closed_world_and_bad_input(mesh):
    w = SimWorld(default_cell(), mesh)
    with pytest.raises(WorldError):
        w.set_joints([0.0] * 5)
    with pytest.raises(WorldError):
        w.set_positioner_yaw(float('nan'))
    w.close()
    w.close()
    with pytest.raises(WorldError):
        w.set_joints(np.zeros(6))
    with pytest.raises(WorldError):
        SimWorld(default_cell(), trimesh.Trimesh())


def test_layout_validation_and_frames():
    lay = default_cell()
    with pytest.raises(CellError):
        lay.with_changes(robot_base=np.zeros((4, 4)))
    with pytest.raises(CellError):
        lay.with_changes(clearance=-0.1)
    with pytest.raises(CellError):
        lay.with_changes(positioner_pose=np.zeros(5))
    with pytest.raises(CellError):
        CellLayout(robot_base=np.eye(4), positioner_base=np.eye(4),
                   positioner_top_height=0.0, positioner_pose=np.zeros(6),
                   workpiece_on_positioner=np.eye(4), tracker=np.eye(4))
    # The workpiece frame is the turntable top plus the fixture, turned about its own axis.
    T0 = lay.world_from_workpiece(0.0)
    T1 = lay.world_from_workpiece(1.0)
    np.testing.assert_allclose(T0[:3, 3], T1[:3, 3], atol=1e-12)
    np.testing.assert_allclose(T0[:3, 2], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(lay.world_from_workpiece_batch(np.array([0.0, 1.0])),
                               np.stack([T0, T1]), atol=1e-12)
    tilted = lay.with_changes(positioner_pose=np.array([0.0, 0.0, 0.05, 0.1, 0.0, 0.0]))
    np.testing.assert_allclose(tilted.world_from_workpiece(0.0),
                               tilted.positioner_base @ np.diag([1.0, 1.0, 1.0, 1.0])
                               @ _tz(tilted.positioner_top_height)
                               @ pose6_matrix([0.0, 0.0, 0.05, 0.1, 0.0, 0.0])
                               @ tilted.workpiece_on_positioner, atol=1e-12)
    # The tracker looks at the scan volume from 2-3 m away, 1.5-3.5 m high.
    Tt = lay.tracker
    horiz = np.hypot(*(Tt[:2, 3] - T0[:2, 3]))
    assert 2.0 <= horiz <= 3.0 and 1.5 <= Tt[2, 3] <= 3.5
    to_casing = T0[:3, 3] + [0, 0, 0.3] - Tt[:3, 3]
    assert np.dot(Tt[:3, 2], to_casing / np.linalg.norm(to_casing)) > math.cos(
        math.radians(30.0))
    with pytest.raises(CellError):
        look_at((0, 0, 0), (0, 0, 0))


def test_default_mount_is_the_90_degree_bracket():
    """The default cell's mount (cell description) is this model's 90 deg bracket."""
    from casescan_scanner_sim.core import robot_model as rm
    np.testing.assert_allclose(default_cell().scanner_mount,
                               rm.angled_mount(rm.DEFAULT_BRACKET_ANGLE), atol=1e-12)
    np.testing.assert_array_equal(rm.DEFAULT_SCANNER_MOUNT, default_cell().scanner_mount)


def _tz(h):
    T = np.eye(4)
    T[2, 3] = h
    return T


def test_positioner_yaw_facing_presents_patch_to_robot():
    lay = default_cell()
    P = np.zeros((4, 4, 4))
    for i, az in enumerate(np.radians([0.0, 90.0, 180.0, -90.0])):
        c, s = math.cos(az), math.sin(az)
        # Outer-wall pose at azimuth az looking at the axis.
        P[i] = np.eye(4)
        P[i, :3, 2] = (-c, -s, 0.0)
        P[i, :3, 0] = (-s, c, 0.0)
        P[i, :3, 1] = np.cross(P[i, :3, 2], P[i, :3, 0])
        P[i, :3, 3] = (0.75 * c, 0.75 * s, 0.3)
    yaw = positioner_yaw_facing(P, lay)
    assert np.all(np.abs(np.diff(yaw)) < math.pi)
    for i in range(4):
        world_pos = (lay.world_from_workpiece(yaw[i]) @ P[i])[:3, 3]
        axis = lay.world_from_workpiece(0.0)[:3, 3]
        az = math.atan2(world_pos[1] - axis[1], world_pos[0] - axis[0])
        assert abs(math.remainder(az - lay.scan_azimuth, 2 * math.pi)) < 1e-9
    seg = positioner_yaw_facing(P, lay, segments=[0, 0, 1, 1])
    assert seg[0] == seg[1] and seg[2] == seg[3]


def test_obstacles_block_the_robot_and_the_tracker(mesh, tmp_path):
    """A box where the arm stands and a mesh (in mm) between tracker and casing."""
    from casescan_planner.core.cell import Obstacle
    from casescan_planner.core.identity import hash_file
    lay = default_cell()
    world0 = SimWorld(lay, mesh)
    world0.set_joints(np.zeros(6))
    elbow = world0.link_pose('link_3')[:3, 3]
    world0.close()
    guard = tmp_path / 'guard.stl'
    trimesh.creation.box((400.0, 400.0, 400.0)).export(str(guard))      # mm
    eye = lay.tracker[:3, 3]
    mid = 0.5 * (eye + lay.world_from_workpiece()[:3, 3])
    cell = lay.with_changes(obstacles=(
        Obstacle('column', tuple(elbow), (0.3, 0.3, 0.3)),
        Obstacle('guard', tuple(mid), (), (0.0, 0.0, 0.3), str(guard), 'mm',
                 hash_file(str(guard)))))
    with SimWorld(cell, mesh) as w:
        assert {'column', 'guard'} <= set(w.body_names.values())
        w.set_joints(np.zeros(6))
        hits = {c.body_b for c in w.check_collisions(0.0)}
        assert 'column' in hits
        ok, body = w.ray_test(eye[None], lay.world_from_workpiece()[None, :3, 3])
        assert ok[0] and body[0] == 'guard'
        lo, hi = w.client.getAABB(w.body_id('guard'))
        np.testing.assert_allclose(np.subtract(hi, lo)[2], 0.4, atol=0.01)   # mm -> m
    trimesh.creation.box((400.0, 400.0, 500.0)).export(str(guard))
    with pytest.raises(WorldError, match='changed since the cell file was read'):
        SimWorld(cell, mesh)
