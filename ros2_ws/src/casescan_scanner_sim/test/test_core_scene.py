"""The cell's frame tree: the URDF chain against the closed-form kinematics and the layout."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from casescan_planner.core import transforms as tf
from casescan_planner.core.cell import default_cell, look_at
from casescan_scanner_sim.core.kinematics import OPWKinematics
from casescan_scanner_sim.core.robot_model import (IRB6700_LIMITS, angled_mount, build_urdf)
from casescan_scanner_sim.core.scene import (CellScene, SceneFrames, compose_tree,
                                             urdf_joints)
from casescan_scanner_sim.errors import SceneError


def _layout():
    """A cell with nothing at identity: rotated robot base, tilted hexapod, other mount."""
    base = default_cell()
    robot = np.eye(4)
    robot[:3, :3] = tf.rot_z(0.3)
    robot[:3, 3] = (-2.0, 0.4, 0.1)
    positioner = np.eye(4)
    positioner[:3, :3] = tf.rot_z(-0.7)
    positioner[:3, 3] = (0.2, -0.1, 0.0)
    return replace(base, robot_base=robot, positioner_base=positioner,
                   positioner_pose=np.array([0.01, -0.02, 0.03, 0.02, -0.03, 0.4]),
                   tracker=look_at((1.0, 2.0, 3.0), (0.0, 0.0, 1.0)),
                   scanner_mount=angled_mount(math.radians(60.0)), yaw=0.25)


def test_chain_matches_the_closed_form_kinematics() -> None:
    """world -> ... -> tool0 -> scanner composed from the URDF's joints equals
    robot_base @ OPW forward(q) @ mount; world -> positioner -> workpiece equals the layout's
    world_from_workpiece(yaw). The OPW solution is written independently of the URDF walk."""
    layout = _layout()
    scene = CellScene(layout, build_urdf(layout.scanner_mount))
    kin = OPWKinematics()
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(IRB6700_LIMITS[:, 0], IRB6700_LIMITS[:, 1])
        yaw = float(rng.uniform(-7.0, 7.0))
        poses = scene.world_poses(q, yaw)
        tool0 = layout.robot_base @ kin.forward(q)
        assert np.allclose(poses['tool0'], tool0, atol=1e-8)
        assert np.allclose(poses['scanner'], tool0 @ layout.scanner_mount, atol=1e-8)
        assert np.allclose(poses['workpiece'], layout.world_from_workpiece(yaw), atol=1e-12)
        assert np.allclose(poses['tracker'], layout.tracker)


def test_static_and_dynamic_frames() -> None:
    layout = default_cell()
    scene = CellScene(layout, build_urdf(layout.scanner_mount))
    static = {(t.parent, t.child) for t in scene.static_transforms()}
    assert static == {('world', 'base_link'), ('world', 'positioner_base'),
                      ('world', 'tracker'), ('link_6', 'flange'), ('flange', 'tool0'),
                      ('tool0', 'scanner_bracket'), ('tool0', 'scanner')}
    mount = [t for t in scene.static_transforms() if t.child == 'scanner'][0]
    assert np.allclose(mount.matrix, layout.scanner_mount, atol=1e-9)
    assert scene.dynamic_frames() == [
        ('base_link', 'link_1'), ('link_1', 'link_2'), ('link_2', 'link_3'),
        ('link_3', 'link_4'), ('link_4', 'link_5'), ('link_5', 'link_6'),
        ('positioner_base', 'workpiece')]
    assert scene.joint_names == tuple(f'joint_{k}' for k in range(1, 7))


def test_batch_equals_single_states() -> None:
    layout = _layout()
    scene = CellScene(layout, build_urdf(layout.scanner_mount))
    rng = np.random.default_rng(3)
    q = rng.uniform(-3.0, 3.0, (9, 6))
    yaw = rng.uniform(-3.0, 3.0, 9)
    trans, quats = scene.dynamic(q, yaw)
    assert trans.shape == (9, 7, 3) and quats.shape == (9, 7, 4)
    assert np.allclose(np.linalg.norm(quats, axis=-1), 1.0)
    for k in range(9):
        t1, q1 = scene.dynamic(q[k], yaw[k])
        assert np.allclose(trans[k], t1) and np.allclose(quats[k], q1)
    with pytest.raises(SceneError, match='shape'):
        scene.dynamic(np.zeros(5), 0.0)


def test_frame_names_are_parameters() -> None:
    layout = default_cell()
    frames = SceneFrames(world='cell', positioner='hexapod', tracker='ctrack',
                         workpiece='casing', robot_prefix='r1/')
    scene = CellScene(layout, build_urdf(layout.scanner_mount), frames)
    pairs = {(t.parent, t.child) for t in scene.static_transforms()}
    assert ('cell', 'r1/base_link') in pairs and ('r1/tool0', 'r1/scanner') in pairs
    assert ('cell', 'hexapod') in pairs and ('cell', 'ctrack') in pairs
    assert scene.dynamic_frames()[-1] == ('hexapod', 'casing')
    assert 'r1/scanner' in scene.world_poses(np.zeros(6), 0.0)
    for bad in ({'world': '/world'}, {'tracker': ''}, {'workpiece': 'a b'},
                {'tracker': 'world'}, {'robot_prefix': '/r1'}):
        with pytest.raises(SceneError):
            SceneFrames(**bad)
    with pytest.raises(SceneError, match='robot links'):
        CellScene(layout, build_urdf(layout.scanner_mount), SceneFrames(tracker='tool0'))


def test_bad_descriptions_and_layouts_are_refused() -> None:
    layout = default_cell()
    with pytest.raises(SceneError, match='XML'):
        urdf_joints('<robot')
    with pytest.raises(SceneError, match='<robot>'):
        urdf_joints('<model/>')
    with pytest.raises(SceneError, match='prismatic'):
        urdf_joints('<robot><joint name="j" type="prismatic"><parent link="a"/>'
                    '<child link="b"/></joint></robot>')
    two_roots = ('<robot><joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
                 '</joint><joint name="k" type="fixed"><parent link="c"/><child link="d"/>'
                 '</joint></robot>')
    with pytest.raises(SceneError, match='one tree'):
        CellScene(layout, two_roots)

    class Tilted:
        """A layout whose yaw does not turn about the workpiece axis."""

        robot_base = layout.robot_base
        positioner_base = layout.positioner_base
        tracker = layout.tracker

        @staticmethod
        def world_from_workpiece(yaw: float) -> np.ndarray:
            T = np.eye(4)
            T[:3, :3] = tf.rot_x(yaw)
            return T

    with pytest.raises(SceneError, match='yaw'):
        CellScene(Tilted(), build_urdf(layout.scanner_mount))


def test_compose_tree_refuses_cycles_and_orphans() -> None:
    eye = np.eye(4)
    assert set(compose_tree({'a': ('w', eye), 'b': ('a', eye)}, 'w')) == {'w', 'a', 'b'}
    with pytest.raises(SceneError, match='cycle'):
        compose_tree({'a': ('b', eye), 'b': ('a', eye)}, 'w')
    with pytest.raises(SceneError, match='not connected'):
        compose_tree({'a': ('x', eye)}, 'w')
