"""Tests of the cell description: cell files, validation, identity (planner core, ROS-free)."""
import copy
import math

import numpy as np
import pytest
import trimesh
import yaml

from casescan_planner.core import cell as cm
from casescan_planner.core import transforms as tf
from casescan_planner.errors import CellError


def _write(tmp_path, data, name='cell.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def _default_data():
    return yaml.safe_load(cm.default_cell_yaml())


def test_default_cell_file_reads_back_to_the_same_cell(tmp_path):
    path = tmp_path / 'cell.yaml'
    path.write_text(cm.default_cell_yaml())
    loaded = cm.load_cell(str(path))
    ref = cm.default_cell()
    assert loaded.identity == ref.identity
    for name in ('robot_base', 'positioner_base', 'workpiece_on_positioner', 'tracker',
                 'scanner_mount', 'scanner_tcp'):
        np.testing.assert_allclose(getattr(loaded, name), getattr(ref, name), atol=1e-15)
    assert loaded.source == str(path)
    assert loaded.turntable == ref.turntable and loaded.tracker_view == ref.tracker_view
    assert (loaded.scan_azimuth, loaded.inner_scan_azimuth) == pytest.approx((math.pi, 0.0))


def test_a_minimal_file_is_the_default_cell_under_another_name(tmp_path):
    cell = cm.load_cell(_write(tmp_path, {'name': 'mine'}))
    assert cell.name == 'mine'
    assert cell.identity.sha256 == cm.default_cell().identity.sha256


def test_the_same_cell_written_another_way_has_the_same_hash(tmp_path):
    """Radians instead of degrees, rpy instead of a look-at point, other key order."""
    ref = cm.default_cell()
    data = {'name': 'radians', 'angles': 'rad',
            'tracker': {'rpy': [float(v) for v in tf.rpy_from_matrix(ref.tracker[:3, :3])],
                        'xyz': [float(v) for v in ref.tracker[:3, 3]]},
            'positioner': {'turntable': {'speed': math.radians(30.0)}},
            'robot': {'base_yaw': 0.0, 'base_xyz': [-2.1, 0.0, 0.0]}}
    cell = cm.load_cell(_write(tmp_path, data))
    assert cell.identity.sha256 == ref.identity.sha256
    assert cell.identity.name == 'radians'


@pytest.mark.parametrize('change', [
    lambda d: d['robot'].update(base_xyz=[-2.101, 0.0, 0.0]),
    lambda d: d['robot'].update(base_yaw=1.0),
    lambda d: d['tracker'].update(look_at=[-0.3, 0.0, 1.01]),
    lambda d: d['tracker'].update(near=1.4),
    lambda d: d['tracker'].update(min_targets=5),
    lambda d: d['positioner']['turntable'].update(limits=[-360, 360]),
    lambda d: d['fixture'].update(height=0.2),
    lambda d: d['scanner'].update(tcp={'xyz': [0, 0, 0.3]}),
    lambda d: d.update(clearance=0.03),
    lambda d: d.update(obstacles=[{'name': 'box', 'center': [2, 2, 1], 'size': [1, 1, 2]}]),
    lambda d: d['controller'].update(scan_signal='doOther'),
], ids=['robot xyz', 'robot yaw', 'tracker view', 'tracker near', 'min targets',
        'turntable limits', 'fixture', 'tcp', 'clearance', 'obstacle', 'signal'])
def test_every_change_changes_the_hash(tmp_path, change):
    data = _default_data()
    change(data)
    assert cm.load_cell(_write(tmp_path, data)).identity.sha256 != \
        cm.default_cell().identity.sha256


def test_presentation_azimuths_follow_the_robot(tmp_path):
    """Without presentation azimuths the outer wall faces the robot, the inner one away."""
    cell = cm.load_cell(_write(tmp_path, {'name': 'side', 'angles': 'deg',
                                          'robot': {'base_xyz': [0.5, 2.3, 0.0],
                                                    'base_yaw': -90}}))
    wp = cell.world_from_workpiece(0.0)[:3, 3]
    assert cell.scan_azimuth == pytest.approx(math.atan2(2.3 - wp[1], 0.5 - wp[0]))
    assert math.cos(cell.inner_scan_azimuth - cell.scan_azimuth) == pytest.approx(-1.0)
    np.testing.assert_allclose(cell.robot_base[:3, 0], [0.0, -1.0, 0.0], atol=1e-12)
    given = cm.load_cell(_write(tmp_path, {'name': 'given', 'angles': 'deg', 'positioner': {
        'presentation': {'outer': 45, 'inner': -30}}}))
    assert (given.scan_azimuth, given.inner_scan_azimuth) == pytest.approx(
        (math.radians(45), math.radians(-30)))


def test_obstacles_boxes_and_meshes(tmp_path):
    mesh_path = tmp_path / 'guard.stl'
    trimesh.creation.box((0.2, 0.3, 0.4)).export(str(mesh_path))
    data = {'name': 'obstacles', 'obstacles': [
        {'name': 'cabinet', 'center': [1.6, 1.9, 0.9], 'size': [0.6, 0.8, 1.8],
         'rpy': [0, 0, 0.5]},
        {'name': 'guard', 'mesh': 'guard.stl', 'xyz': [1, 0, 0], 'units': 'm'}]}
    cell = cm.load_cell(_write(tmp_path, data))
    box, guard = cell.obstacles
    assert box.size == (0.6, 0.8, 1.8) and not box.is_mesh
    np.testing.assert_allclose(box.pose[:3, :3], tf.rot_z(0.5), atol=1e-12)
    assert guard.is_mesh and guard.mesh == str(mesh_path) and len(guard.mesh_sha256) == 64
    before = cell.identity.sha256
    trimesh.creation.box((0.2, 0.3, 0.5)).export(str(mesh_path))
    assert cm.load_cell(_write(tmp_path, data)).identity.sha256 != before
    # the written file keeps a box obstacle; a mesh one is refused by the writer
    text = cm.cell_yaml(cell.with_changes(obstacles=(box,)))
    back = yaml.safe_load(text)
    assert back['obstacles'][0]['name'] == 'cabinet'
    with pytest.raises(CellError, match='mesh'):
        cm.cell_yaml(cell)


BAD_CASES = [
    ({'robot': {'base_xyz': [1, 2]}}, 'robot.base_xyz must be a list of 3 numbers'),
    ({'robot': {'base_xyz': [1, 2, 'x']}}, 'robot.base_xyz[2] must be a number'),
    ({'robot': {'base_xyz': [100, 0, 0]}}, 'robot.base_xyz[0] must be a number in [-50, 50]'),
    ({'robot': {'model': 'KUKA KR 16'}}, "robot.model must be one of ['ABB IRB 6700"),
    ({'robot': {'bse_xyz': [0, 0, 0]}}, 'robot.bse_xyz is not a cell key'),
    ({'robt': {}}, 'robt is not a cell key'),
    ({'angles': 'grad'}, "angles must be one of ['rad', 'deg']"),
    ({'positioner': {'kind': 'turntable'}}, 'positioner.kind must be one of'),
    ({'positioner': {'top_height': -1}}, 'positioner.top_height must be a number in'),
    ({'positioner': {'pose': [0, 0, 0]}}, 'positioner.pose must be a list of 6 numbers'),
    ({'positioner': {'turntable': {'limits': [10, -10]}}}, 'positioner.turntable.limits'),
    ({'positioner': {'turntable': {'limits': 'none'}}},
     'positioner.turntable.limits must be [lower, upper] (rad) or unlimited'),
    ({'positioner': {'turntable': {'speed': 0}}}, 'positioner.turntable.speed must be'),
    ({'positioner': {'turntable': {'home': 400, 'limits': [-360, 360]}}, 'angles': 'deg'},
     'positioner.turntable.home must lie within'),
    ({'positioner': {'geometry': {'leg_radius': -0.1}}}, 'positioner.geometry.leg_radius'),
    ({'fixture': {'height': 'high'}}, 'fixture.height must be a number'),
    ({'scanner': {'mount': {'xyz': [0, 0]}}}, 'scanner.mount.xyz must be a list of 3'),
    ({'scanner': {'mass': 0}}, 'scanner.mass must be a number in'),
    ({'tracker': {'xyz': [1, 1, 2]}}, 'tracker.xyz is given without an orientation'),
    ({'tracker': {'rpy': [0, 0, 0], 'look_at': [0, 0, 0]}}, 'give one of them'),
    ({'tracker': {'xyz': [1, 1, 2], 'look_at': [1, 1, 2]}}, 'tracker.look_at'),
    ({'tracker': {'near': 5.0}}, 'tracker.near must be < tracker.far'),
    ({'tracker': {'half_angle_h': 95}, 'angles': 'deg'},
     'tracker.half_angle_h must be a number in'),
    ({'tracker': {'min_targets': 2.5}}, 'tracker.min_targets must be an integer'),
    ({'clearance': 0.9}, 'clearance must be a number in [0, 0.5] m'),
    ({'obstacles': {'name': 'a'}}, 'obstacles must be a list'),
    ({'obstacles': [{'center': [0, 0, 0], 'size': [1, 1, 1]}]},
     'obstacles[0].name is required'),
    ({'obstacles': [{'name': 'a', 'center': [0, 0, 0]}]}, 'obstacles[0].size is required'),
    ({'obstacles': [{'name': 'a', 'center': [0, 0, 0], 'size': [1, 0, 1]}]},
     'obstacles[0].size[1] must be a number in'),
    ({'obstacles': [{'name': 'robot', 'center': [0, 0, 0], 'size': [1, 1, 1]}]},
     "obstacles[0].name must not be one of the cell's own bodies"),
    ({'obstacles': [{'name': 'a', 'center': [0, 0, 0], 'size': [1, 1, 1]},
                    {'name': 'a', 'center': [1, 0, 0], 'size': [1, 1, 1]}]},
     'obstacles[1].name is already the name of obstacles[0]'),
    ({'obstacles': [{'name': 'a', 'mesh': 'nope.stl'}]}, 'obstacles[0].mesh must name a mesh'),
    ({'obstacles': [{'name': 'a', 'center': [0, 0, 0], 'size': [1, 1, 1], 'colour': 1}]},
     'obstacles[0].colour is not a cell key'),
    ({'controller': {'scan_signal': '1bad'}}, 'controller.scan_signal must be a RAPID '
                                              'identifier'),
    ({'controller': {'positioner_axis': 'g'}}, 'controller.positioner_axis must be one of'),
]


@pytest.mark.parametrize('change,words', BAD_CASES, ids=[w for _, w in BAD_CASES])
def test_a_malformed_cell_file_names_the_field(tmp_path, change, words):
    data = {'name': 'bad'}
    data.update(copy.deepcopy(change))
    path = _write(tmp_path, data)
    with pytest.raises(CellError) as info:
        cm.load_cell(path)
    text = str(info.value)
    assert words in text and path in text, text


def test_file_level_errors(tmp_path):
    with pytest.raises(CellError, match='cannot read cell file'):
        cm.load_cell(str(tmp_path / 'missing.yaml'))
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: [unclosed\n')
    with pytest.raises(CellError, match='not valid YAML'):
        cm.load_cell(str(bad))
    bad.write_text('- a list\n')
    with pytest.raises(CellError, match='must hold a mapping'):
        cm.load_cell(str(bad))
    bad.write_text('robot: {}\n')
    with pytest.raises(CellError, match='name is required'):
        cm.load_cell(str(bad))
    assert cm.cell_or_default('').identity == cm.default_cell().identity


def test_turntable_limits(tmp_path):
    free = cm.default_cell().turntable
    assert free.unlimited
    free.check_yaw(np.radians([-2160.0, 180.0]))
    cell = cm.load_cell(_write(tmp_path, {'name': 'limited', 'angles': 'deg', 'positioner': {
        'turntable': {'limits': [-400, 400]}}}))
    assert cell.turntable.limits == pytest.approx((math.radians(-400), math.radians(400)))
    cell.turntable.check_yaw(np.radians([-399.0, 399.0]))
    with pytest.raises(CellError, match=r'positioner_yaw\[1\] = 401.00 deg is outside'):
        cell.turntable.check_yaw(np.radians([0.0, 401.0]))


def test_layout_refuses_what_the_models_cannot_represent():
    ref = cm.default_cell()
    tilted = ref.robot_base @ np.block([[tf.rot_x(0.1), np.zeros((3, 1))],
                                        [np.zeros((1, 3)), np.ones((1, 1))]])
    with pytest.raises(CellError, match='upright'):
        ref.with_changes(robot_base=tilted)
    with pytest.raises(CellError, match='fixture'):
        ref.with_changes(workpiece_on_positioner=cm.xyz_rpy_matrix((0.1, 0, 0.1), (0, 0, 0)))
    with pytest.raises(CellError, match='turntable limits'):
        ref.with_changes(yaw=2.0, turntable=cm.TurntableAxis(limits=(-1.0, 1.0)))
    with pytest.raises(CellError, match='unique'):
        box = cm.Obstacle('a', (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
        ref.with_changes(obstacles=(box, box))


def test_cli_checks_and_writes(tmp_path, capsys):
    out = tmp_path / 'default.yaml'
    assert cm.main(['--write-default', str(out)]) == 0
    assert out.read_text() == cm.default_cell_yaml()
    assert cm.main(['--check', str(out)]) == 0
    assert cm.default_cell().identity.short in capsys.readouterr().out
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: x\nclearance: 2\n')
    assert cm.main(['--check', str(bad)]) == 1
    assert 'clearance must be a number' in capsys.readouterr().err
