"""Exports parsed back: RAPID, CSV and JSON compared pose by pose with the plan.

The oracle of every check is the plan itself and the documented file formats (RAPID data
layouts in :mod:`casescan_common.testing.rapid`, the CSV columns and JSON keys of
:mod:`casescan_planner.core.export`); quaternion orders are reordered by index here, not
through :mod:`casescan_planner.core.transforms`, so a wrong conversion there fails too.
"""
import csv
import io
import json
import math

import numpy as np
import pytest

from casescan_common.testing.rapid import RapidSyntaxError, parse_aggregate, parse_rapid
from casescan_planner.core.casing import paper_casing
from casescan_planner.core.cell import ControllerNames, default_cell
from casescan_planner.core.export import poses_csv, poses_json, rapid_module, write_plan
from casescan_planner.core.kinds import ADJUST, KIND_NAMES, RISE, SCAN
from casescan_planner.core.plan import PlanOptions, paper_options, plan_scan
from casescan_planner.core.scanner import paper_scanner

CSV_COLUMNS = ['index', 'kind', 'kind_name', 'trigger', 'ring', 'x', 'y', 'z', 'qx', 'qy',
               'qz', 'qw', 'positioner_yaw']


@pytest.fixture(scope='module', params=['paper4', 'model_both'])
def plan(request):
    """The paper's Table 4 plan (outer wall) and a model plan of both walls."""
    if request.param == 'paper4':
        return plan_scan(paper_casing(), paper_scanner(), paper_options(4))
    return plan_scan(paper_casing(), paper_scanner(), PlanOptions(method='model',
                                                                  surfaces='both'))


def _wxyz(q_xyzw):
    q = np.asarray(q_xyzw, dtype=float)
    return q[..., [3, 0, 1, 2]]


def _yaw_deg(plan, cell):
    """Turntable angle per pose the program must hold: the plan's, else the cell's home."""
    if plan.positioner_yaw is None:
        return np.full(len(plan), math.degrees(cell.yaw))
    return np.degrees(plan.positioner_yaw)


def _angle(q1, q2):
    """Rotation angle between two unit quaternions of the same order, rad."""
    d = min(1.0, abs(float(np.dot(q1, q2))))
    return 2.0 * math.acos(d)


def test_rapid_robtargets_are_the_plan_poses(plan):
    mod = parse_rapid(rapid_module(plan))
    targets = mod.robtargets()
    assert list(targets) == [f'p{i:04d}' for i in range(len(plan))]
    pos = np.array([t.position_mm for t in targets.values()]) / 1000.0
    quat = np.array([t.quat_wxyz for t in targets.values()])
    # 3 decimals of mm, 7 decimals of the quaternion
    np.testing.assert_allclose(pos, plan.positions, rtol=0, atol=0.51e-6)
    np.testing.assert_allclose(quat, _wxyz(plan.quaternions), rtol=0, atol=0.51e-7)
    # the turntable angle (deg) in the positioner's external axis (eax_a), the others unused
    cell = default_cell()
    assert cell.controller.positioner_axis == 'a'
    np.testing.assert_allclose([t.extax[0] for t in targets.values()], _yaw_deg(plan, cell),
                               rtol=0, atol=0.51e-6)
    for t in targets.values():
        assert t.robconf == (0.0, 0.0, 0.0, 0.0)
        assert t.extax[1:] == (9e9,) * 5


def test_rapid_program_runs_the_plan_in_order_with_the_trigger(plan):
    """Walk PROC main as a controller would: targets in plan order, trigger per segment."""
    mod = parse_rapid(rapid_module(plan))
    assert list(mod.procs) == ['main']
    speeds = mod.of_type('speeddata')
    do = None
    moves = []  # (target, speed, trigger state during the move)
    for ins in mod.procs['main']:
        if ins.name == 'SetDO':
            assert ins.args[0] == 'doScanTrigger'
            do = {'0': 0, '1': 1}[ins.args[1]]
        elif ins.name in ('MoveJ', 'MoveL'):
            assert do is not None, 'the trigger output is set before the first motion'
            assert ins.args[2] == 'fine' and ins.args[3] == 'tScanner'
            assert ins.switches == {'WObj': 'wCasing'}
            moves.append((ins.name, ins.args[0], ins.args[1], do))
        elif ins.name == 'ActUnit':
            assert ins.args == ('STN1',) and not moves, 'the positioner unit is activated first'
        else:
            assert ins.name in ('ConfL', 'ConfJ'), ins
    assert do == 0, 'the trigger is low when the program ends'
    assert moves[0][:2] == ('MoveJ', 'p0000') and moves[0][3] == 0
    assert [m[0] for m in moves[1:]] == ['MoveL'] * (len(plan) - 1)
    assert [m[1] for m in moves] == [f'p{i:04d}' for i in range(len(plan))]
    trig = np.array([m[3] for m in moves[1:]], dtype=bool)
    np.testing.assert_array_equal(trig, plan.trigger[1:])
    # Timing of the moves at their speeds: scan and rise moves at the plan's speed (Eq. 18's
    # Q / v), every posture adjustment within the plan's adjustment time.
    q = _wxyz(plan.quaternions)
    scan_rise_time = 0.0
    for i, (_, _, speed, _) in enumerate(moves[1:], start=1):
        v_tcp, v_ori = speeds[speed][0], speeds[speed][1]
        dist_mm = 1000.0 * float(np.linalg.norm(plan.positions[i] - plan.positions[i - 1]))
        turn_deg = math.degrees(_angle(q[i], q[i - 1]))
        kind = int(plan.kinds[i])
        if kind in (SCAN, RISE):
            assert v_tcp == pytest.approx(1000.0 * plan.speed)
            scan_rise_time += max(dist_mm / v_tcp, turn_deg / v_ori)
        elif kind == ADJUST:
            assert turn_deg / v_ori <= plan.adjust_time * (1 + 1e-6) + 1e-9, i
            assert dist_mm / v_tcp <= plan.adjust_time + 1e-9, i
    assert scan_rise_time == pytest.approx(plan.path_length / plan.speed, rel=1e-5)


def test_rapid_tool_and_work_object(plan):
    """Tool data from the cell's mount, TCP, mass and CoG; the work object coordinated with the
    positioner unit and lifted by the fixture height; robtargets are the TCP poses."""
    base = default_cell()
    tcp = np.eye(4)
    tcp[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]   # 90 deg about z
    tcp[:3, 3] = (0.01, -0.02, 0.3)
    lift = np.eye(4)
    lift[2, 3] = 0.125
    cell = base.with_changes(scanner_tcp=tcp, scanner_mass=2.25, scanner_cog=(0.0, 0.005, 0.1),
                             workpiece_on_positioner=lift,
                             controller=ControllerNames(module='M2', tool='tLaser',
                                                        work_object='wPart',
                                                        scan_signal='doLaser',
                                                        positioner_unit='TT1',
                                                        positioner_axis='c'))
    mod = parse_rapid(rapid_module(plan, cell))
    assert mod.name == 'M2'
    storage, _, tool = mod.data['tLaser']
    assert storage == 'PERS' and tool[0] is True
    # tool0 <- TCP = mount @ tcp, composed here from the cell's two transforms
    mount = base.scanner_mount
    expect = mount @ tcp
    np.testing.assert_allclose(np.array(tool[1][0]) / 1000, expect[:3, 3], atol=0.51e-6)
    got_r = _matrix_wxyz(tool[1][1])
    np.testing.assert_allclose(got_r, expect[:3, :3], atol=1e-6)
    assert tool[2][0] == pytest.approx(2.25)
    np.testing.assert_allclose(np.array(tool[2][1]) / 1000, (0.0, 0.005, 0.1), atol=1e-4)
    _, _, wobj = mod.data['wPart']
    assert wobj[:3] == [False, False, 'TT1']          # not robot-held, moved by unit TT1
    assert wobj[3] == [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]
    assert wobj[4] == [[0.0, 0.0, 125.0], [1.0, 0.0, 0.0, 0.0]]
    targets = mod.robtargets()
    # the robtarget is the TCP in the workpiece frame: plan pose @ tcp
    i = len(plan) // 2
    P = np.eye(4)
    P[:3, :3] = _matrix_wxyz(_wxyz(plan.quaternions[i]))
    P[:3, 3] = plan.positions[i]
    t = targets[f'p{i:04d}']
    np.testing.assert_allclose(np.array(t.position_mm) / 1000, (P @ tcp)[:3, 3], atol=0.51e-6)
    np.testing.assert_allclose(_matrix_wxyz(t.quat_wxyz), (P @ tcp)[:3, :3], atol=1e-6)
    assert t.extax[2] == pytest.approx(_yaw_deg(plan, cell)[i], abs=0.51e-6)
    assert t.extax[:2] + t.extax[3:] == (9e9,) * 5
    main = mod.procs['main']
    assert [ins.args for ins in main if ins.name == 'ActUnit'] == [('TT1',)]
    assert {ins.args[0] for ins in main if ins.name == 'SetDO'} == {'doLaser'}
    assert {ins.switches.get('WObj') for ins in main if ins.name.startswith('Move')} == {'wPart'}


def _matrix_wxyz(q):
    """Rotation matrix of a unit quaternion (w, x, y, z), written out (not transforms.py)."""
    w, x, y, z = (float(v) for v in q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_csv_rows_are_the_plan_poses(plan):
    rows = list(csv.DictReader(io.StringIO(poses_csv(plan))))
    assert list(rows[0]) == CSV_COLUMNS
    assert len(rows) == len(plan)
    assert [int(r['index']) for r in rows] == list(range(len(plan)))
    kinds = np.array([int(r['kind']) for r in rows])
    np.testing.assert_array_equal(kinds, plan.kinds)
    assert [r['kind_name'] for r in rows] == [KIND_NAMES[int(k)] for k in plan.kinds]
    assert set(KIND_NAMES.values()) >= {'scan', 'adjust'}
    np.testing.assert_array_equal([r['trigger'] == '1' for r in rows], plan.trigger)
    np.testing.assert_array_equal([int(r['ring']) for r in rows], plan.ring_index)
    xyz = np.array([[float(r[k]) for k in 'xyz'] for r in rows])
    quat = np.array([[float(r[k]) for k in ('qx', 'qy', 'qz', 'qw')] for r in rows])
    np.testing.assert_allclose(xyz, plan.positions, rtol=0, atol=0.51e-9)
    np.testing.assert_allclose(quat, plan.quaternions, rtol=0, atol=0.51e-9)
    np.testing.assert_allclose([float(r['positioner_yaw']) for r in rows],
                               np.radians(_yaw_deg(plan, default_cell())), rtol=0, atol=1e-12)


def test_json_is_the_plan(plan):
    d = json.loads(poses_json(plan))
    assert d['method'] == plan.method and d['frame_id'] == 'workpiece'
    for key in ('speed', 'adjust_time', 'scan_length', 'rise_length', 'path_length',
                'posture_count', 'estimated_duration', 'transfer_length'):
        assert d[key] == getattr(plan, key), key
    assert d['casing']['features'] == len(plan.casing.features) > 0
    for key in ('bottom_radius', 'height', 'cone_angle', 'wall_thickness'):
        assert d['casing'][key] == getattr(plan.casing, key)
    assert len(d['rings']) == len(plan.rings)
    for got, ring in zip(d['rings'], plan.rings):
        for key in ('index', 'surface', 'height', 'radius', 'deflection_angle', 'postures',
                    'first_pose', 'pose_count'):
            assert got[key] == getattr(ring, key), key
    assert len(d['poses']) == len(plan)
    np.testing.assert_array_equal([p['position'] for p in d['poses']], plan.positions)
    np.testing.assert_array_equal([p['quaternion'] for p in d['poses']], plan.quaternions)
    assert [p['kind'] for p in d['poses']] == [KIND_NAMES[int(k)] for k in plan.kinds]
    np.testing.assert_array_equal([p['trigger'] for p in d['poses']], plan.trigger)
    np.testing.assert_array_equal([p['ring'] for p in d['poses']], plan.ring_index)
    np.testing.assert_allclose([p['positioner_yaw'] for p in d['poses']],
                               np.radians(_yaw_deg(plan, default_cell())), rtol=0, atol=1e-12)
    assert d['cell'] is None                      # paper / model plans are for any cell
    assert d['exported_for_cell']['sha256'] == default_cell().identity.sha256
    # the rings' pose ranges partition the poses of the ring indices they name
    for ring in plan.rings:
        ids = {p['ring'] for p in d['poses'][ring.first_pose:ring.first_pose + ring.pose_count]}
        assert ids == {ring.index}


def test_write_plan_writes_the_same_texts(plan, tmp_path):
    for ext, text in (('mod', rapid_module(plan)), ('csv', poses_csv(plan)),
                      ('json', poses_json(plan))):
        path = write_plan(plan, str(tmp_path / f'plan.{ext}'))
        with open(path, encoding='utf-8') as f:
            assert f.read() == text, ext


@pytest.mark.parametrize('text, problem', [
    ('MODULE M\n    CONST robtarget p0 := [[0,0,0],[1,0,0,0],[0,0,0,0],[9E+09,9E+09,9E+09,'
     '9E+09,9E+09,9E+09]];\n', 'no ENDMODULE'),
    ('MODULE M\n    PROC main()\n        MoveL p0, v, fine, t;\nENDMODULE\n', 'no ENDPROC'),
    ('MODULE M\n    PROC main()\n        MoveL p9, v, fine, t;\n    ENDPROC\nENDMODULE\n',
     'no declared robtarget'),
    ('MODULE M\n    CONST robtarget p0 := [[0,0,0],[1,0,0,0.5],[0,0,0,0],[9E+09,9E+09,9E+09,'
     '9E+09,9E+09,9E+09]];\nENDMODULE\n', 'not of unit length'),
    ('MODULE M\n    CONST speeddata v := [1,2,3,4]\nENDMODULE\n', 'expected a data'),
    ('MODULE M\n    CONST speeddata v := [1 2,3,4];\nENDMODULE\n', 'expected , or ]'),
    ('MODULE M\n    CONST speeddata v := [1,2,3,4;\nENDMODULE\n', 'is not closed'),
])
def test_rapid_reader_refuses_broken_modules(text, problem):
    """The reader is a check of the module, not a pass-through."""
    with pytest.raises(RapidSyntaxError, match=problem):
        mod = parse_rapid(text)
        mod.robtargets()


def test_rapid_reader_literals():
    assert parse_aggregate('[[1,-2.5],["a",TRUE],9E+09]') == [[1.0, -2.5], ['a', True], 9e9]
    with pytest.raises(RapidSyntaxError):
        parse_aggregate('[1,2')
