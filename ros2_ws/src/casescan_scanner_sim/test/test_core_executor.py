"""Unit tests of casescan_scanner_sim.core.executor (frame-by-frame plan execution).

Uses the real kinematics, cell layout, laser scanner (Embree over the paper casing) and
tracker model; the world is a small PyBullet scene with the same interface as SimWorld
(scanner pose by forward kinematics, named boxes for line-of-sight tests).
"""
import math

import numpy as np
import pybullet
import pytest

from casescan_planner.core import transforms as tf
from casescan_planner.core.kinds import ADJUST, APPROACH, RETREAT, SCAN
from casescan_planner.core.casing import paper_casing
from casescan_planner.core.scanner import paper_scanner
from casescan_scanner_sim.core import executor as ex
from casescan_scanner_sim.core.pose_path import PosePath
from casescan_planner.core.cell import default_cell
from casescan_scanner_sim.core.kinematics import OPWKinematics
from casescan_scanner_sim.core.laser import LaserScanner
from casescan_scanner_sim.core.tracker import TrackerModel
from casescan_scanner_sim.errors import ExecutionError

AZIMUTH = math.radians(135.0)
CASING = paper_casing(with_features=False)
MESH = CASING.mesh(0.01)


class FixtureWorld:
    """PyBullet DIRECT scene with SimWorld's interface: FK scanner pose, named boxes."""

    def __init__(self, layout, kinematics) -> None:
        self.layout = layout
        self.kin = kinematics
        self.q = np.zeros(6)
        self.yaw = 0.0
        self.client = pybullet.connect(pybullet.DIRECT)
        self.names = {}
        self.collide_with = []

    def add_box(self, name, center, half_extents):
        shape = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half_extents,
                                              physicsClientId=self.client)
        body = pybullet.createMultiBody(0, shape, basePosition=list(center),
                                        physicsClientId=self.client)
        self.names[body] = name

    def set_joints(self, q):
        self.q = np.asarray(q, dtype=float)

    def set_positioner_yaw(self, yaw):
        self.yaw = float(yaw)

    def scanner_pose(self, q=None):
        q = self.q if q is None else q
        return self.layout.robot_base @ self.kin.forward(q) @ self.layout.scanner_mount

    def check_collisions(self, margin):
        return list(self.collide_with)

    def ray_test(self, starts, ends):
        res = pybullet.rayTestBatch(np.asarray(starts).tolist(), np.asarray(ends).tolist(),
                                    physicsClientId=self.client)
        return (np.array([r[0] >= 0 for r in res]),
                np.array([self.names.get(r[0], '') for r in res], dtype=object))

    def close(self):
        pybullet.disconnect(self.client)


def _pose(z: float, s: float, tilt: float = 0.0) -> np.ndarray:
    """Scanner pose at the outer wall: azimuth AZIMUTH, height z, tangent offset s (m)."""
    r = CASING.bottom_radius + z * math.tan(CASING.cone_angle) + 0.30
    er = np.array([math.cos(AZIMUTH), math.sin(AZIMUTH), 0.0])
    et = np.array([-math.sin(AZIMUTH), math.cos(AZIMUTH), 0.0])
    zz = -er
    T = np.eye(4)
    T[:3, 0] = et
    T[:3, 1] = np.cross(zz, et)
    T[:3, 2] = zz
    T[:3, :3] = T[:3, :3] @ tf.rot_y(tilt)
    T[:3, 3] = r * er + np.array([0.0, 0.0, z]) + s * et
    return T


def _plan():
    poses = [_pose(0.3, -0.08), _pose(0.3, 0.04), _pose(0.3, 0.04, math.radians(4)),
             _pose(0.3, 0.10, math.radians(4)), _pose(0.38, 0.10, math.radians(4))]
    kinds = np.array([APPROACH, SCAN, ADJUST, SCAN,
                      RETREAT], dtype=np.uint8)
    pos = np.array([T[:3, 3] for T in poses])
    quat = np.array([tf.quat_from_matrix(T[:3, :3]) for T in poses])
    return PosePath(pos, quat, kinds, kinds == SCAN, np.zeros(5, np.int64))


@pytest.fixture
def cell():
    layout = default_cell()
    kin = OPWKinematics()
    world = FixtureWorld(layout, kin)
    laser = LaserScanner(MESH, paper_scanner(), n_threads=1)
    tracker = TrackerModel.from_cell(layout)
    yield layout, kin, world, laser, tracker
    world.close()
    laser.close()


def _executor(cell, **kwargs):
    layout, kin, world, laser, tracker = cell
    opts = kwargs.pop('options', ex.ExecutorOptions(point_rate=12000.0, seed=3))
    return ex.ScanExecutor(kwargs.pop('plan', _plan()), layout, laser, tracker, kin, world,
                           options=opts, **kwargs)


def test_points_only_in_scan_segments_and_on_surface(cell):
    run = _executor(cell)
    frames = list(run.frames())
    st = run.stats
    assert st.state == ex.SUCCEEDED, st.message
    assert st.unreachable == [] and st.ik_failures == 0
    assert st.tracked_fraction == 1.0 and st.tracking_losses == 0
    with_points = [f for f in frames if len(f.points)]
    assert with_points and st.points == sum(len(f.points) for f in frames)
    assert all(f.sample.kind == SCAN and f.sample.trigger for f in with_points)
    assert not any(len(f.points) for f in frames if f.sample.kind != SCAN)
    # about point_rate / frame_rate rays per scan frame, most of them hit the wall
    assert np.mean([len(f.points) for f in with_points]) > 0.5 * 12000 / 60
    pts = np.concatenate([f.points for f in with_points]).astype(float)
    r = np.hypot(pts[:, 0], pts[:, 1])
    assert np.all(np.abs(r - CASING.outer_radius(pts[:, 2])) < 2e-3)
    assert st.simulated_duration == pytest.approx(run.program.duration, abs=1.0 / 60)
    assert st.last_completed_index == 4 and st.poses_executed == 5
    # tracker poses at 60 Hz, near the true pose
    meas = [f for f in frames if f.measured_pose is not None]
    assert len(meas) >= len(frames) - 1
    err = max(np.linalg.norm(f.measured_pose[:3, 3] - f.scanner_pose[:3, 3]) for f in meas)
    assert err < 3e-4
    hb = [f.heartbeat for f in frames if f.heartbeat is not None]
    assert len(hb) == pytest.approx(st.simulated_duration * 10, abs=2)


def test_no_points_while_trigger_low(cell):
    run = _executor(cell, trigger_source=lambda sample: False)
    frames = list(run.frames())
    assert run.stats.state == ex.SUCCEEDED
    assert run.stats.points == 0 and not any(f.measuring for f in frames)
    assert all(f.tracked for f in frames)


def test_no_points_while_tracker_blocked(cell):
    layout, kin, world, laser, tracker = cell
    # a screen right in front of the tracker's cameras
    R = layout.tracker[:3, :3]
    world.add_box('screen', layout.tracker[:3, 3] + R @ [0.0, 0.0, 0.3], [0.8, 0.8, 0.8])
    run = _executor(cell)
    frames = list(run.frames())
    st = run.stats
    assert st.state == ex.SUCCEEDED
    assert st.points == 0 and not any(f.tracked for f in frames)
    assert st.tracked_fraction == 0.0 and st.tracking_losses == 2  # two scan moves
    assert all(f.measured_pose is None for f in frames)


def test_start_index_resumes(cell):
    run = _executor(cell, start_index=3)
    frames = list(run.frames())
    st = run.stats
    assert st.state == ex.SUCCEEDED
    # starts at pose 2 and moves into poses 3 and 4 only
    assert frames[0].scanner_pose[:3, 3] == pytest.approx(_plan().positions[2], abs=1e-6)
    assert st.poses_executed == 2 and st.last_completed_index == 4
    assert st.points > 0
    full = _executor(cell)
    assert run.program.duration < full.program.duration
    with pytest.raises(ExecutionError, match='out of range'):
        _executor(cell, start_index=5)


def test_pause_halts_robot_and_resumes(cell):
    run = _executor(cell)
    gen = run.frames()
    frames = []
    for f in gen:
        frames.append(f)
        if f.index == 150:
            break
    assert frames[-1].sample.kind == SCAN and len(frames[-1].points)
    run.pause('door opened')
    held = [next(gen) for _ in range(60)]
    assert all(f.paused and f.protective_stop and not f.program_running for f in held)
    assert all(len(f.points) == 0 and not f.scan_active for f in held)
    assert len({f.motion_time for f in held}) == 1
    assert held[-1].sim_time == pytest.approx(held[0].sim_time + 59 / 60)
    assert all(np.array_equal(f.joints, held[0].joints) for f in held)
    assert held[0].message == 'door opened'
    run.resume()
    rest = list(gen)
    assert rest[0].motion_time == pytest.approx(held[0].motion_time + 1 / 60)
    assert len(rest[0].points) > 0
    st = run.stats
    assert st.state == ex.SUCCEEDED and st.protective_stops == 1
    assert st.simulated_duration == pytest.approx(run.program.duration + 60 / 60, abs=2 / 60)


def test_cancel(cell):
    run = _executor(cell)
    for f in run.frames():
        if f.index == 10:
            run.cancel('operator')
    assert run.stats.state == ex.CANCELED and run.stats.message == 'operator'
    assert run.stats.frames == 11


def test_unreachable_pose_aborts_before_moving(cell):
    plan = _plan()
    plan.positions[3] = [5.0, 5.0, 0.3]
    run = _executor(cell, plan=plan)
    assert list(run.frames()) == []
    st = run.stats
    assert st.state == ex.ABORTED and [i for i, _ in st.unreachable] == [3]
    assert 'out of reach' in st.unreachable[0][1] and 'unreachable' in st.message


def test_collisions_reported_with_pose_index(cell):
    layout, kin, world, laser, tracker = cell

    class Contact:
        body_a = 'robot'
        link_a = 'link_5'
        body_b = 'casing'
        link_b = ''

    world.collide_with = [Contact()]
    run = _executor(cell)
    run.run()
    poses = sorted({i for i, _ in run.stats.collisions})
    assert poses == [1, 2, 3, 4]
    assert all(b == 'robot/link_5|casing' for _, b in run.stats.collisions)


def test_unreachable_pose_skipped_with_retreat_and_approach(cell):
    plan = _plan()
    plan.positions[3] = [5.0, 5.0, 0.3]
    opts = ex.ExecutorOptions(point_rate=12000.0, seed=3, unreachable='skip')
    run = _executor(cell, plan=plan, options=opts)
    frames = list(run.frames())
    st = run.stats
    assert st.state == ex.SUCCEEDED, st.message
    assert [i for i, _ in st.unreachable] == [3] and 'out of reach' in st.unreachable[0][1]
    # the scan move into the unreachable pose is lost and reported; the first one is not
    assert [i for i, _ in st.skipped_scan_moves] == [3]
    assert 'unreachable pose 3' in st.skipped_scan_moves[0][1]
    assert st.skipped_scan_length > 0.0 and 'skipped' in st.message
    assert st.points > 0 and st.ik_failures == 0
    assert all(f.sample.kind == SCAN for f in frames if len(f.points))
    assert {f.sample.pose_index for f in frames if len(f.points)} == {1}
    # the robot retreated from pose 2 and approached pose 4 (no frame near pose 3)
    assert min(np.linalg.norm(f.scanner_pose[:3, 3] - plan.positions[3]) for f in frames) > 1.0
    np.testing.assert_allclose(frames[-1].scanner_pose[:3, 3], plan.positions[4], atol=1e-6)
    assert st.last_completed_index == 4 and st.poses_executed == 4


def test_positioner_follow_turns_only_outside_scan_moves(cell):
    run = _executor(cell)
    assert run.stats.positioner == 'follow'
    for seg in run.program.segments:
        if seg.kind == SCAN:
            assert seg.yaw0 == seg.yaw1
    frames = list(run.frames())
    # the patch at azimuth 135 deg is turned to the robot (scan azimuth pi) during the
    # first scan move (untilted poses)
    first_scan = [f for f in frames if f.sample.pose_index == 1]
    assert all(f.yaw == pytest.approx(math.pi - AZIMUTH) for f in first_scan)
    opts = ex.ExecutorOptions(point_rate=12000.0, seed=3, positioner_mode='fixed')
    fixed = _executor(cell, options=opts)
    assert fixed.stats.positioner == 'fixed'
    assert all(seg.yaw0 == seg.yaw1 == 0.0 for seg in fixed.program.segments)
    with pytest.raises(ExecutionError, match='positioner_mode'):
        _executor(cell, options=ex.ExecutorOptions(positioner_mode='spin'))
    with pytest.raises(ExecutionError, match='unreachable'):
        _executor(cell, options=ex.ExecutorOptions(unreachable='ignore'))


def test_executed_plan_is_the_program_of_the_run(cell):
    """executed_plan(): the plan's poses (mount flip only turns about the viewing axis) and
    the yaw the run uses; in follow mode every scan pose is presented toward the robot."""
    from casescan_planner.core.plan import PlanOptions, plan_scan

    layout = cell[0]
    plan = plan_scan(CASING, paper_scanner(), PlanOptions(method='model', surfaces='outer'))
    assert plan.positioner_yaw is None
    run = _executor(cell, plan=plan)
    done = run.executed_plan()
    assert done.positioner_yaw.shape == (len(plan),) and run.stats.positioner == 'follow'
    np.testing.assert_array_equal(done.kinds, plan.kinds)
    np.testing.assert_array_equal(done.trigger, plan.trigger)
    np.testing.assert_allclose(done.positions, plan.positions, rtol=0, atol=1e-12)
    Rp = tf.pose_matrix(plan.positions, plan.quaternions)[:, :3, :3]
    Rd = tf.pose_matrix(done.positions, done.quaternions)[:, :3, :3]
    np.testing.assert_allclose(Rd[:, :, 2], Rp[:, :, 2], atol=1e-9)     # same viewing axis
    # world azimuth of each triggered scan pose: the turntable turns the workpiece by the
    # yaw about its axis, which stands at the world origin in the default cell
    scan = np.flatnonzero(plan.trigger & (plan.kinds == SCAN))
    az = np.arctan2(plan.positions[scan, 1], plan.positions[scan, 0]) + done.positioner_yaw[scan]
    off = np.angle(np.exp(1j * (az - layout.scan_azimuth)))
    assert np.max(np.abs(off)) < math.radians(15.0), np.degrees(np.max(np.abs(off)))
    opts = ex.ExecutorOptions(point_rate=12000.0, seed=3, positioner_mode='fixed')
    fixed = _executor(cell, plan=plan, options=opts).executed_plan()
    np.testing.assert_array_equal(fixed.positioner_yaw, np.full(len(plan), layout.yaw))
