"""Tests of the IRB 6700 model and its closed-form OPW kinematics (ROS-free)."""
import math
import xml.etree.ElementTree as ET

import numpy as np
import pybullet
import pytest
from pybullet_utils import bullet_client
from scipy.optimize import least_squares

from casescan_planner.core import transforms as tf
from casescan_scanner_sim.core import robot_model as rm
from casescan_scanner_sim.core.kinematics import (OPWKinematics, REASON_JOINT_LIMIT,
                                                  REASON_OK, REASON_OUT_OF_REACH,
                                                  REASON_WRIST_SINGULARITY,
                                                  max_joint_speed_ratio, wrap_to_pi)
from casescan_scanner_sim.errors import KinematicsError

LIM = rm.IRB6700_LIMITS


@pytest.fixture(scope='module')
def kin():
    return OPWKinematics()


def random_q(n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(LIM[:, 0], LIM[:, 1], (n, 6))


def pose_errors(Ta, Tb):
    """Max position error (m) and max rotation-matrix entry error per pose pair."""
    dp = np.linalg.norm(Ta[..., :3, 3] - Tb[..., :3, 3], axis=-1)
    dr = np.abs(Ta[..., :3, :3] - Tb[..., :3, :3]).max(axis=(-2, -1))
    return dp, dr


def test_joint_table_matches_spec():
    deg = np.degrees(LIM)
    np.testing.assert_allclose(deg, [[-170, 170], [-65, 85], [-180, 70], [-300, 300],
                                     [-130, 130], [-360, 360]], atol=1e-9)
    np.testing.assert_allclose(np.degrees(rm.IRB6700_SPEED_LIMITS),
                               [110, 110, 110, 190, 150, 210], atol=1e-9)
    p = rm.IRB6700_OPW
    assert (p.a1, p.a2, p.b, p.c1, p.c2, p.c3, p.c4) == (0.320, -0.200, 0.0, 0.780, 1.125,
                                                         1.1425, 0.200)
    origins = [j.origin for j in rm.IRB6700_JOINTS]
    assert origins == [(0, 0, 0.780), (0.320, 0, 0), (0, 0, 1.125), (0, 0, 0.200),
                       (1.1425, 0, 0), (0.200, 0, 0)]


def test_opw_forward_equals_joint_table_chain(kin):
    q = random_q(300, 1)
    T = kin.forward(q)
    for i in range(q.shape[0]):
        ref = rm.chain_forward(q[i])['tool0']
        dp, dr = pose_errors(T[i], ref)
        assert dp < 1e-12 and dr < 1e-12


def _urdf_chain_fk(urdf_text, q):
    """Double-precision FK read straight from a URDF file (base_link -> tool0)."""
    root = ET.fromstring(urdf_text)
    by_child = {j.find('child').get('link'): j for j in root.findall('joint')}
    chain = []
    link = 'tool0'
    while link != 'base_link':
        j = by_child[link]
        chain.append(j)
        link = j.find('parent').get('link')
    chain.reverse()
    T = np.eye(4)
    qi = iter(q)
    for j in chain:
        o = j.find('origin')
        xyz = [float(v) for v in o.get('xyz').split()]
        rpy = [float(v) for v in o.get('rpy').split()]
        step = np.eye(4)
        step[:3, :3] = tf.matrix_from_rpy(*rpy)
        step[:3, 3] = xyz
        T = T @ step
        if j.get('type') == 'revolute':
            axis = np.array([float(v) for v in j.find('axis').get('xyz').split()])
            rot = np.eye(4)
            rot[:3, :3] = tf.matrix_from_quat(tf.quat_from_axis_angle(axis, next(qi)))
            T = T @ rot
    return T


def test_opw_forward_equals_shipped_urdf(kin):
    text = (rm.urdf_dir() / rm.URDF_ROBOT_SCANNER).read_text()
    q = random_q(200, 2)
    T = kin.forward(q)
    for i in range(q.shape[0]):
        dp, dr = pose_errors(T[i], _urdf_chain_fk(text, q[i]))
        # The file carries 10 significant digits (pi/2 -> 1.570796327: 3e-10 rad).
        assert dp < 1e-9 and dr < 1e-9


def test_opw_forward_equals_pybullet_link_state(kin):
    """PyBullet's URDF importer stores link frames in float32, so ~1e-7 m is its floor."""
    p = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    try:
        rid = p.loadURDF(str(rm.urdf_dir() / rm.URDF_ROBOT_SCANNER), useFixedBase=True)
        idx = {p.getJointInfo(rid, i)[12].decode(): i for i in range(p.getNumJoints(rid))}
        jidx = {p.getJointInfo(rid, i)[1].decode(): i for i in range(p.getNumJoints(rid))}
        q = random_q(300, 3)
        T = kin.forward(q)
        worst_p = worst_r = 0.0
        for i in range(q.shape[0]):
            for name, v in zip(rm.JOINT_NAMES, q[i]):
                p.resetJointState(rid, jidx[name], float(v))
            st = p.getLinkState(rid, idx['tool0'], computeForwardKinematics=True)
            dp, dr = pose_errors(tf.pose_matrix(st[4], st[5]), T[i])
            worst_p, worst_r = max(worst_p, dp), max(worst_r, dr)
        assert worst_p < 2e-6 and worst_r < 2e-6
    finally:
        p.disconnect()


def test_shipped_urdf_files_are_generator_output():
    d = rm.urdf_dir()
    assert (d / rm.URDF_ROBOT).read_text() == rm.build_urdf(None)
    assert (d / rm.URDF_ROBOT_SCANNER).read_text() == rm.build_urdf(rm.DEFAULT_SCANNER_MOUNT)


def test_ik_round_trip_thousands_of_poses(kin):
    q = random_q(5000, 4)
    T = kin.forward(q)
    sols, ok = kin.solve_branches(T)
    assert ok.any(axis=1).all()
    Tb = kin.forward(np.nan_to_num(sols.reshape(-1, 6))).reshape(q.shape[0], 8, 4, 4)
    dp, dr = pose_errors(Tb, T[:, None])
    assert dp[ok].max() < 1e-9
    assert dr[ok].max() < 1e-9
    # The configuration that made the pose is among the solutions (modulo 2 pi).
    d = np.abs(wrap_to_pi(sols - q[:, None, :])).max(axis=2)
    assert (np.nanmin(d, axis=1) < 1e-7).all()


def test_solutions_respect_joint_limits(kin):
    q = random_q(3000, 5)
    # Push some poses toward the limits to exercise rejection.
    T = kin.forward(q)
    qs, valid, _ = kin.classify(T)
    v = qs[valid]
    assert np.all(v >= LIM[:, 0]) and np.all(v <= LIM[:, 1])
    for i in range(0, 3000, 150):
        sols = kin.inverse(T[i])
        assert np.all(sols >= LIM[:, 0]) and np.all(sols <= LIM[:, 1])
        dp, dr = pose_errors(kin.forward(sols), T[i][None])
        assert dp.max() < 1e-9 and dr.max() < 1e-9
    # A pose whose every reachable solution is out of limits is reported as such.
    Tj = np.eye(4)
    Tj[:3, 3] = (-2.3, 0.0, 1.0)
    res = kin.inverse_nearest(Tj, np.zeros(6))
    assert res.q is None and res.reason == REASON_JOINT_LIMIT
    assert kin.inverse(Tj).shape == (0, 6)


# Configurations with all 8 solutions inside the limits, away from limits and singularity.
EIGHT = np.radians([[-42.8, -51.4, -14.9, 258.9, -76.1, 93.7],
                    [126.2, -23.7, -39.5, -60.2, 29.4, -218.4],
                    [28.0, -49.3, -69.4, -66.1, 53.7, -296.5]])


@pytest.mark.parametrize('q', list(EIGHT))
def test_all_eight_solutions_found(kin, q):
    T = kin.forward(q)
    sols = kin.inverse(T, include_wraps=False)
    assert sols.shape == (8, 6)
    dp, dr = pose_errors(kin.forward(sols), T[None])
    assert dp.max() < 1e-9 and dr.max() < 1e-9
    # Pairwise distinct configurations (modulo 2 pi).
    for a in range(8):
        for b in range(a + 1, 8):
            assert np.abs(wrap_to_pi(sols[a] - sols[b])).max() > 1e-3
    # Completeness: a numeric solver from many random starts finds nothing else.
    canon = wrap_to_pi(kin.solve_branches(T)[0][0])
    rng = np.random.default_rng(7)

    def residual(x):
        Tx = kin.forward(x)
        return np.concatenate([Tx[:3, 3] - T[:3, 3], (Tx[:3, :3] - T[:3, :3]).ravel()])

    found = 0
    for _ in range(60):
        x0 = rng.uniform(-math.pi, math.pi, 6)
        r = least_squares(residual, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
        if np.abs(r.fun).max() < 1e-9:
            found += 1
            d = np.abs(wrap_to_pi(canon - wrap_to_pi(r.x)[None])).max(axis=1)
            assert np.nanmin(d) < 1e-5, f'numeric solution {r.x} not among the 8'
    assert found >= 10


def test_wrap_variants_of_j4_and_j6(kin):
    q = np.radians([10.0, 20.0, -30.0, 100.0, 45.0, 30.0])
    T = kin.forward(q)
    with_wraps = kin.inverse(T)
    without = kin.inverse(T, include_wraps=False)
    assert with_wraps.shape[0] > without.shape[0]
    assert np.any(np.isclose(with_wraps[:, 5], q[5] - 2 * math.pi))
    assert np.any(np.isclose(with_wraps[:, 3], q[3] - 2 * math.pi))
    dp, dr = pose_errors(kin.forward(with_wraps), T[None])
    assert dp.max() < 1e-9 and dr.max() < 1e-9
    # inverse_nearest picks the wrap continuous with the reference.
    ref = q.copy()
    ref[5] -= 2 * math.pi
    res = kin.inverse_nearest(T, ref + 0.01)
    assert res.reason == REASON_OK
    np.testing.assert_allclose(res.q, ref, atol=1e-9)


def test_inverse_nearest_is_continuous(kin):
    q = random_q(400, 8)
    T = kin.forward(q)
    qs, reason, branch = kin.inverse_batch(T, q + 0.01)
    usable = np.abs(np.sin(q[:, 4])) > kin.singularity_threshold
    np.testing.assert_allclose(qs[usable], q[usable], atol=1e-8)
    for i in range(0, 400, 40):
        if usable[i]:
            r = kin.inverse_nearest(T[i], q[i] + 0.01)
            np.testing.assert_allclose(r.q, qs[i], atol=1e-12)
            assert r.branch == branch[i]


def test_follow_equals_the_per_frame_numpy_choice(kin):
    # a continuous joint path with j4/j6 crossing +-pi (so the wraps matter), one frame
    # without any solution, and a start that is not on the path
    t = np.linspace(0.0, 1.0, 300)[:, None]
    q_path = np.array([0.3, 0.2, -0.1, 2.5, 0.8, 2.0]) \
        + t * np.array([0.6, 0.3, 0.4, 1.8, -0.3, 2.6])
    q_all, valid, _ = kin.classify(kin.forward(q_path))
    valid = valid.copy()
    valid[120] = False
    start = q_path[0] + 0.02
    got, ok = kin.follow(q_all, valid, start)
    prev = start
    lo, hi = kin.limits[:, 0], kin.limits[:, 1]
    for k in range(len(q_path)):
        assert ok[k] == bool(valid[k].any())
        if valid[k].any():
            cand = kin._nearest_wrap(q_all[k], prev)
            b = int(np.argmin(np.where(valid[k], kin.distance(cand, prev), np.inf)))
            prev = np.clip(cand[b], lo, hi)
        assert np.array_equal(got[k], prev)
    # it tracks the path across the wraps (j6 ends above pi)
    np.testing.assert_allclose(got[ok], q_path[ok], atol=1e-8)
    assert got[-1, 5] > math.pi


def test_failure_reasons(kin):
    far = np.eye(4)
    far[:3, 3] = (4.0, 0.0, 1.0)
    assert kin.inverse_nearest(far, np.zeros(6)).reason == REASON_OUT_OF_REACH
    # Arm stretched straight (both elbow solutions coincide) with q5 = 0.
    q3 = -math.atan2(-0.2, 1.1425) - math.pi / 2.0
    sing = kin.forward([0.0, math.radians(30.0), q3, 0.0, 0.0, 0.0])
    r = kin.inverse_nearest(sing, np.zeros(6))
    assert r.q is None and r.reason == REASON_WRIST_SINGULARITY
    assert r.solutions.shape[0] > 0
    qs, reason, branch = kin.inverse_batch(np.stack([far, sing]), np.zeros(6))
    assert list(reason) == [REASON_OUT_OF_REACH, REASON_WRIST_SINGULARITY]
    assert np.isnan(qs).all() and list(branch) == [-1, -1]


def test_inverse_path_unwraps_j6_and_stays_on_branch(kin):
    q0 = np.radians([5.0, 10.0, -20.0, 0.0, 60.0, -170.0])
    T0 = kin.forward(q0)
    # Spin the tool about its own z axis by 500 deg in 5 deg steps: j6 goes from -170 deg
    # through +180 up to 330 deg (inside its +/-360 deg range) without a jump.
    angles = np.radians(np.arange(0.0, 505.0, 5.0))
    T = np.array([T0 @ np.block([[tf.rot_z(a), np.zeros((3, 1))], [np.zeros((1, 3)), 1.0]])
                  for a in angles])
    path = kin.inverse_path(T, q_start=q0)
    assert not path.unreachable and not path.joint_jumps
    assert len(set(path.branch.tolist())) == 1
    np.testing.assert_allclose(np.diff(path.q[:, 5]), math.radians(5.0), atol=1e-9)
    assert path.q[-1, 5] == pytest.approx(math.radians(330.0))
    # Past the +360 deg limit the path has to unwind: reported as a joint jump.
    more = np.radians(np.arange(505.0, 560.0, 5.0))
    T2 = np.concatenate([T, [T0 @ np.block([[tf.rot_z(a), np.zeros((3, 1))],
                                           [np.zeros((1, 3)), 1.0]]) for a in more]])
    path2 = kin.inverse_path(T2, q_start=q0)
    assert path2.joint_jumps and path2.joint_jumps[0] == len(angles) + 6
    assert np.all(path2.q[:, 5] <= LIM[5, 1])
    np.testing.assert_allclose(path.q[:, :5], np.tile(q0[:5], (len(angles), 1)), atol=1e-9)


def test_max_joint_speed_ratio():
    a = np.zeros(6)
    b = np.radians([55.0, 0.0, 0.0, 0.0, 0.0, 105.0])
    assert max_joint_speed_ratio(a, b, 1.0) == pytest.approx(0.5)
    assert max_joint_speed_ratio(a, b, 0.25) == pytest.approx(2.0)
    batch = max_joint_speed_ratio(np.zeros((2, 6)), np.stack([b, 2 * b]), np.array([1.0, 1.0]))
    assert batch == pytest.approx(1.0)
    with pytest.raises(KinematicsError):
        max_joint_speed_ratio(a, b, 0.0)


@pytest.mark.parametrize('bad', [np.zeros((3, 3)), np.zeros((2, 4, 3)),
                                 np.full((4, 4), np.nan)])
def test_bad_pose_input_raises(kin, bad):
    with pytest.raises(KinematicsError):
        kin.solve_branches(bad)


def test_bad_joint_input_raises(kin):
    with pytest.raises(KinematicsError):
        kin.forward(np.zeros(5))
    with pytest.raises(KinematicsError):
        kin.forward([0, 0, 0, 0, 0, float('inf')])
    with pytest.raises(KinematicsError):
        kin.inverse(np.zeros((2, 4, 4)))
    with pytest.raises(KinematicsError):
        rm.angled_mount(math.radians(120.0))
