"""Unit tests of casescan_scanner_sim.core.tracker (optical tracker model)."""
import math

import numpy as np
import pybullet
import pytest

from casescan_planner.core import transforms as tf
from casescan_scanner_sim.core.robot_model import SCANNER_BODY_SIZE
from casescan_scanner_sim.core.tracker import TrackerModel, default_targets
from casescan_scanner_sim.errors import TrackerError


class BoxWorld:
    """A PyBullet DIRECT world of named boxes with the ``ray_test`` of SimWorld."""

    def __init__(self) -> None:
        self.client = pybullet.connect(pybullet.DIRECT)
        self.names: dict = {}

    def add_box(self, name: str, center, half_extents, quat=(0, 0, 0, 1)) -> int:
        """Add a static box (world frame, m) and return its body id."""
        shape = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half_extents,
                                              physicsClientId=self.client)
        body = pybullet.createMultiBody(0, shape, basePosition=center,
                                        baseOrientation=quat, physicsClientId=self.client)
        self.names[body] = name
        return body

    def ray_test(self, starts, ends):
        """First hit of each ray: ``(hit (N,) bool, body names (N,))``."""
        res = pybullet.rayTestBatch(np.asarray(starts).tolist(), np.asarray(ends).tolist(),
                                    physicsClientId=self.client)
        hit = np.array([r[0] >= 0 for r in res])
        names = np.array([self.names.get(r[0], '') for r in res], dtype=object)
        return hit, names

    def close(self) -> None:
        """Disconnect."""
        pybullet.disconnect(self.client)


def _tracker_pose() -> np.ndarray:
    """Tracker at the origin looking along world +x, camera bar along world +y."""
    R = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    T = np.eye(4)
    T[:3, :3] = R
    return T


def _scanner_pose(distance: float = 2.5) -> np.ndarray:
    """Scanner at ``distance`` on the tracker axis, turned so its back, -x end and -y side
    face the tracker."""
    # scanner z along world +x (looking away), then turned about its own axes
    base = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    R = base @ tf.rot_y(math.radians(40.0)) @ tf.rot_x(math.radians(-35.0))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [distance, 0.0, 0.0]
    return T


def _scanner_body(world: BoxWorld, T: np.ndarray) -> None:
    """The default scanner body box at scanner pose ``T`` (as in default_targets)."""
    sx, sy, sz = SCANNER_BODY_SIZE
    center = T[:3, :3] @ np.array([0.0, 0.0, -sz / 2]) + T[:3, 3]
    world.add_box('scanner', center, [sx / 2, sy / 2, sz / 2], tf.quat_from_matrix(T[:3, :3]))


@pytest.fixture
def world():
    w = BoxWorld()
    yield w
    w.close()


def test_default_targets_on_body_faces():
    pts, nrm = default_targets()
    assert pts.shape == (20, 3) and nrm.shape == (20, 3)
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0)
    # every target sits on the face its normal points out of
    sx, sy, sz = SCANNER_BODY_SIZE
    lo, hi = np.array([-sx / 2, -sy / 2, -sz]), np.array([sx / 2, sy / 2, 0.0])
    for p, n in zip(pts, nrm):
        axis = int(np.argmax(np.abs(n)))
        assert p[axis] == pytest.approx(hi[axis] if n[axis] > 0 else lo[axis])


def test_tracked_in_free_view_despite_own_body(world):
    T = _scanner_pose()
    _scanner_body(world, T)
    # a tracker housing around the cameras does not block its own view
    world.add_box('tracker', [0.0, 0.0, 0.0], [0.05, 0.5, 0.08])
    tracker = TrackerModel(_tracker_pose())
    vis = tracker.visibility(T, world)
    assert vis.tracked, vis.reason()
    assert vis.n_visible >= tracker.min_targets
    assert np.all(vis.in_volume)
    # targets facing away (the +x end, +y side, front) are not visible
    assert not np.all(vis.facing)
    assert np.all(vis.visible == vis.facing)


def test_single_target_hidden_by_small_box(world):
    T = _scanner_pose()
    _scanner_body(world, T)
    tracker = TrackerModel(_tracker_pose())
    before = tracker.visibility(T, world)
    k = int(np.nonzero(before.visible)[0][0])
    p = before.targets_world[k]
    towards = -p / np.linalg.norm(p)
    world.add_box('obstacle', p + 0.03 * towards, [0.012, 0.012, 0.012])
    after = tracker.visibility(T, world)
    assert not after.visible[k]
    assert 'obstacle' in after.blockers
    others = np.arange(len(before.visible)) != k
    assert np.array_equal(after.visible[others], before.visible[others])


def test_tracking_lost_behind_wall(world):
    T = _scanner_pose()
    world.add_box('casing', [1.2, 0.0, 0.0], [0.01, 1.0, 1.0])
    tracker = TrackerModel(_tracker_pose())
    vis = tracker.visibility(T, world)
    assert not vis.tracked and vis.n_visible == 0
    assert vis.blockers == ('casing',)
    assert 'hidden by casing' in vis.reason()


def test_too_few_targets_lost(world):
    T = _scanner_pose()
    tracker = TrackerModel(_tracker_pose())
    n = tracker.visibility(T, world).n_visible
    assert TrackerModel(_tracker_pose(), min_targets=n).visibility(T, world).tracked
    assert not TrackerModel(_tracker_pose(), min_targets=n + 1).visibility(T, world).tracked


@pytest.mark.parametrize('distance', [1.0, 4.5])
def test_outside_working_volume(world, distance):
    tracker = TrackerModel(_tracker_pose())
    vis = tracker.visibility(_scanner_pose(distance), world)
    assert not vis.tracked and not np.any(vis.in_volume)
    assert 'outside the working volume' in vis.reason()


def test_outside_half_angle(world):
    tracker = TrackerModel(_tracker_pose())
    T = _scanner_pose()
    inside = tracker.visibility(T, world)
    assert inside.tracked
    # 30 deg to the side (along the camera bar), beyond the 25 deg half angle
    T[:3, 3] = [2.5 * math.cos(math.radians(30)), 2.5 * math.sin(math.radians(30)), 0.0]
    assert not np.any(tracker.in_volume(tracker.visibility(T, world).targets_world))


def test_facing_away_not_visible(world):
    T = _scanner_pose()
    T[:3, :3] = tf.rot_z(math.pi) @ T[:3, :3]  # turned around: the hidden faces to the tracker
    T[:3, 3] = [2.5, 0.0, 0.0]
    tracker = TrackerModel(_tracker_pose())
    first = tracker.visibility(_scanner_pose(), world)
    vis = tracker.visibility(T, world)
    assert not np.any(vis.facing & first.facing)


def test_measurement_noise_statistics():
    tracker = TrackerModel(_tracker_pose(), sigma_position=4e-5, sigma_orientation=6e-6)
    rng = np.random.default_rng(7)
    T = _scanner_pose()
    n = 4000
    dp = np.empty((n, 3))
    ang = np.empty(n)
    q_true = tf.quat_from_matrix(T[:3, :3])
    for i in range(n):
        M = tracker.measure(T, rng)
        dp[i] = M[:3, 3] - T[:3, 3]
        ang[i] = tf.quat_angle_between(tf.quat_from_matrix(M[:3, :3]), q_true)
    assert np.abs(dp.mean(axis=0)).max() < 4 * 4e-5 / math.sqrt(n)
    assert dp.std(axis=0) == pytest.approx([4e-5] * 3, rel=0.06)
    # rotation angle of a 3-D isotropic Gaussian rotation vector: RMS = sqrt(3) sigma
    assert math.sqrt(np.mean(ang ** 2)) == pytest.approx(math.sqrt(3) * 6e-6, rel=0.06)
    assert np.array_equal(tracker.measure(T, rng, noise=False), T)


@pytest.mark.parametrize('kwargs', [dict(near=3.0, far=2.0), dict(min_targets=0),
                                    dict(min_targets=21), dict(half_angle_h=2.0),
                                    dict(pose=np.eye(3))])
def test_bad_parameters(kwargs):
    args = dict(pose=_tracker_pose())
    args.update(kwargs)
    with pytest.raises(TrackerError):
        TrackerModel(**args)
