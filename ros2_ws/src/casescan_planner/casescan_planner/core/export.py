"""Robot program and pose exports of a scan plan: ABB RAPID module, CSV and JSON.

The RAPID module is the paper's offline-programmed path (section 4.2) for the whole cell
(the cell description, :mod:`casescan_planner.core.cell`, gives every name and frame):

* ``tooldata`` of the scanner: the TCP in ``tool0`` (``scanner.mount`` then ``scanner.tcp``),
  mass and centre of gravity;
* ``wobjdata`` of the casing, coordinated with the turntable's mechanical unit:
  ``[FALSE, FALSE, "<unit>", uframe, oframe]`` (the robot does not hold it; ``ufprog FALSE``:
  the user frame moves with the unit ``ufmec``, the controller takes it from the unit's
  calibrated base frame - the turntable's face plate - and its axis angle); ``oframe``
  lifts it by the fixture height to the casing's bottom centre, z along the casing axis:
  the workpiece frame of the plan;
* one ``robtarget`` per plan pose: the TCP in the workpiece frame in mm, quaternion
  ``[q1, q2, q3, q4] = (w, x, y, z)``, configuration ``[0, 0, 0, 0]`` (configuration
  monitoring off), and the turntable angle in degrees in the external axis
  ``controller.positioner_axis`` (the others ``9E+09``: not connected). In a coordinated
  work object the robot's pose is in the moving frame, so the angle goes into ``extax``,
  not into the pose;
* ``speeddata`` from the plan (scan moves at ``speed``, posture adjustments at
  ``adjust_angle / adjust_time``, turntable at the cell's yaw speed), ``MoveJ`` to the first
  pose, ``MoveL`` for every other one, ``SetDO`` of ``controller.scan_signal`` high before
  and low after every scan move (``fine`` points, so the output switches at the move's
  ends), ``ActUnit`` of the positioner unit at the start.

A plan without ``positioner_yaw`` (``paper``, ``model``) keeps the turntable at the cell's
home angle; to export what the simulator runs for such a plan (the turntable following the
scan), export :func:`casescan_scanner_sim.core.executor.executed_plan`. Positions in the
RAPID file are in mm and degrees as RAPID requires; CSV and JSON are SI (m, rad).
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_planner.core.cell import CellLayout, EXTERNAL_AXES, default_cell
from casescan_planner.core.kinds import ADJUST, APPROACH, KIND_NAMES, RETREAT, RISE, SCAN
from casescan_planner.core.plan import ScanPlan
from casescan_planner.errors import CellError, ExportError, PlannerError

#: RAPID's value of an external axis that is not connected.
EXTAX_UNUSED = '9E+09'


@dataclass(frozen=True)
class RapidOptions:
    """Settings of the RAPID export that are not the cell's.

    :param transfer_speed: TCP speed of approach / retreat motions, m/s.
    """

    transfer_speed: float = 0.2


def _num(x: float, digits: int = 3) -> str:
    """Format a number for RAPID (no exponent for ordinary values, no '-0').

    :param x: the value.
    :param digits: decimals.
    :returns: text.
    """
    text = f'{x:.{digits}f}'
    if float(text) == 0.0:
        text = f'{0.0:.{digits}f}'
    return text


def _pose_text(position_m: Sequence[float], quat_xyzw: Sequence[float]) -> str:
    """RAPID ``pose`` literal ``[[x, y, z], [q1, q2, q3, q4]]`` in mm.

    :param position_m: position, m.
    :param quat_xyzw: orientation (x, y, z, w).
    :returns: text.
    """
    p = np.asarray(position_m, dtype=float) * 1000.0
    q = tf.quat_to_wxyz(np.asarray(quat_xyzw, dtype=float))
    return ('[[' + ','.join(_num(v, 3) for v in p) + '],['
            + ','.join(_num(v, 7) for v in q) + ']]')


def _speed_text(v_tcp_mm: float, v_ori_deg: float, v_reax_deg: float) -> str:
    """RAPID ``speeddata`` literal ``[v_tcp, v_ori, v_leax, v_reax]``.

    :param v_tcp_mm: TCP speed, mm/s.
    :param v_ori_deg: reorientation speed, deg/s.
    :param v_reax_deg: rotating external axes, deg/s.
    :returns: text.
    """
    return f'[{_num(v_tcp_mm, 2)},{_num(v_ori_deg, 2)},5000,{_num(v_reax_deg, 2)}]'


def program_yaw(plan: ScanPlan, cell: CellLayout) -> np.ndarray:
    """Turntable angle per pose in the program: the plan's, or the cell's home angle.

    :param plan: the plan.
    :param cell: the cell.
    :returns: ``(N,)`` rad.
    :raises ExportError: when an angle lies outside the cell's turntable limits.
    """
    n = len(plan)
    yaw = np.full(n, float(cell.yaw)) if plan.positioner_yaw is None else \
        np.asarray(plan.positioner_yaw, dtype=float)
    if yaw.shape != (n,) or not np.all(np.isfinite(yaw)):
        raise ExportError(f'positioner_yaw must hold {n} finite angles, got {yaw.shape}')
    try:
        cell.turntable.check_yaw(yaw)
    except CellError as exc:
        raise ExportError(f'cannot export for cell {cell.identity}: {exc}') from exc
    return yaw


def program_poses(plan: ScanPlan, cell: CellLayout) -> np.ndarray:
    """TCP poses of the program in the workpiece frame: the plan's poses times the TCP.

    :param plan: the plan (scanner poses).
    :param cell: the cell (``scanner_tcp``).
    :returns: ``(N, 4, 4)``.
    """
    P = tf.pose_matrix(plan.positions, plan.quaternions)
    return P @ np.asarray(cell.scanner_tcp, dtype=float)[None]


def rapid_module(plan: ScanPlan, cell: Optional[CellLayout] = None,
                 options: RapidOptions = RapidOptions()) -> str:
    """Write a plan as an ABB RAPID module (text) for a cell (see the module docstring).

    :param plan: the plan.
    :param cell: the cell it runs in (default :func:`~casescan_planner.core.cell.default_cell`).
    :param options: export settings.
    :returns: the ``.mod`` text.
    :raises ExportError: on an empty plan, bad settings, a plan made for another cell, or a
        turntable angle outside the cell's limits.
    """
    cell = cell or default_cell()
    if len(plan) == 0:
        raise ExportError('cannot export an empty plan')
    if plan.cell is not None and plan.cell.sha256 != cell.identity.sha256:
        raise ExportError(f'the plan was made for cell {plan.cell}, not for cell '
                          f'{cell.identity}: export it for the cell it was made for')
    if not options.transfer_speed > 0.0:
        raise ExportError(f'transfer_speed must be > 0 m/s, got {options.transfer_speed}')
    ctl = cell.controller
    yaw = program_yaw(plan, cell)
    T = program_poses(plan, cell)
    pos, quat = T[:, :3, 3], tf.quat_from_matrix(T[:, :3, :3])
    axis = EXTERNAL_AXES.index(ctl.positioner_axis)
    adjust_angles = [r.adjust_angle for r in plan.rings] or [0.1]
    v_ori_adjust = math.degrees(max(adjust_angles)) / max(plan.adjust_time, 1e-3)
    v_reax = math.degrees(cell.turntable.speed)
    sig = ctl.scan_signal
    tool_pose = cell.tool_frame()
    lines: List[str] = []
    add = lines.append
    add(f'MODULE {ctl.module}')
    casing = plan.casing.identity if plan.casing is not None else None
    add(f'    ! Generated by casescan: scan path of casing {casing or "(not named)"}.')
    add(f'    ! Cell {cell.identity}; plan made for '
        + (f'cell {plan.cell}.' if plan.cell is not None else 'no cell (any cell).'))
    add(f'    ! Method {plan.method}; {len(plan.rings)} rings; {len(plan)} poses; '
        f'Q = {plan.path_length:.4f} m; N = {plan.posture_count}; '
        f'T = {plan.estimated_duration:.2f} s.')
    add(f'    ! Scan speed {plan.speed} m/s, posture adjustment {plan.adjust_time} s.')
    add(f'    ! Positioner: mechanical unit {ctl.positioner_unit}, turntable angle (deg) in '
        f'robtarget extax eax_{ctl.positioner_axis}.')
    add(f'    ! {ctl.work_object} is coordinated with {ctl.positioner_unit}: its user frame '
        'is the unit\'s (the turntable face plate),')
    add(f'    ! oframe lifts it by the fixture height ({cell.fixture_height:.4f} m) to the '
        'casing\'s bottom centre (the workpiece frame).')
    add(f'    ! Output {sig} is high during every scan move.')
    cog = np.asarray(cell.scanner_cog, dtype=float) * 1000.0
    add(f'    PERS tooldata {ctl.tool} := [TRUE,'
        + _pose_text(tool_pose[:3, 3], tf.quat_from_matrix(tool_pose[:3, :3]))
        + f',[{_num(cell.scanner_mass, 3)},[' + ','.join(_num(v, 1) for v in cog)
        + '],[1,0,0,0],0,0,0]];')
    add(f'    PERS wobjdata {ctl.work_object} := [FALSE,FALSE,"{ctl.positioner_unit}",'
        '[[0,0,0],[1,0,0,0]],'
        + _pose_text((0.0, 0.0, cell.fixture_height), (0.0, 0.0, 0.0, 1.0)) + '];')
    add(f'    CONST speeddata vScan := {_speed_text(plan.speed * 1000.0, 30.0, v_reax)};')
    add(f'    CONST speeddata vAdjust := '
        f'{_speed_text(plan.speed * 1000.0, v_ori_adjust, v_reax)};')
    add(f'    CONST speeddata vTransfer := '
        f'{_speed_text(options.transfer_speed * 1000.0, 60.0, v_reax)};')
    for i in range(len(plan)):
        extax = [EXTAX_UNUSED] * len(EXTERNAL_AXES)
        extax[axis] = _num(math.degrees(float(yaw[i])), 6)
        add(f'    CONST robtarget p{i:04d} := ' + _pose_text(pos[i], quat[i])[:-1]
            + f',[0,0,0,0],[{",".join(extax)}]];')
    add('')
    add('    PROC main()')
    add('        ConfL \\Off;')
    add('        ConfJ \\Off;')
    add(f'        ActUnit {ctl.positioner_unit};')
    add(f'        SetDO {sig}, 0;')
    where = f'{ctl.tool} \\WObj:={ctl.work_object}'
    add(f'        MoveJ p0000, vTransfer, fine, {where};')
    current_ring = -1
    for i in range(1, len(plan)):
        kind = int(plan.kinds[i])
        ring = int(plan.ring_index[i])
        if ring != current_ring and kind != RETREAT and ring < len(plan.rings):
            r = plan.rings[ring]
            add(f'        ! Ring {ring}: {r.surface} wall, z = {r.height:.4f} m, '
                f'{r.postures} postures, gamma {math.degrees(r.deflection_angle):.3f} deg')
            current_ring = ring
        if kind == SCAN:
            add(f'        SetDO {sig}, 1;')
            add(f'        MoveL p{i:04d}, vScan, fine, {where};')
            add(f'        SetDO {sig}, 0;')
        elif kind == ADJUST:
            add(f'        MoveL p{i:04d}, vAdjust, fine, {where};')
        elif kind == RISE:
            add(f'        MoveL p{i:04d}, vScan, fine, {where};')
        elif kind in (APPROACH, RETREAT):
            add(f'        MoveL p{i:04d}, vTransfer, fine, {where};')
        else:
            raise ExportError(f'pose {i} has an unknown segment kind {kind}')
    add(f'        SetDO {sig}, 0;')
    add('    ENDPROC')
    add('ENDMODULE')
    return '\n'.join(lines) + '\n'


def poses_csv(plan: ScanPlan, cell: Optional[CellLayout] = None) -> str:
    """Poses as CSV text (header + one row per pose), SI units, workpiece frame.

    Columns: ``index, kind, kind_name, trigger, ring, x, y, z, qx, qy, qz, qw,
    positioner_yaw`` (scanner poses, m and (x, y, z, w); turntable angle, rad: the plan's,
    or the cell's home angle).

    :param plan: the plan.
    :param cell: the cell (default: the default cell; only its home angle is used).
    :returns: CSV text.
    """
    yaw = program_yaw(plan, cell or default_cell())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator='\n')
    w.writerow(['index', 'kind', 'kind_name', 'trigger', 'ring', 'x', 'y', 'z', 'qx', 'qy',
                'qz', 'qw', 'positioner_yaw'])
    for i in range(len(plan)):
        k = int(plan.kinds[i])
        w.writerow([i, k, KIND_NAMES[k], int(bool(plan.trigger[i])), int(plan.ring_index[i])]
                   + [repr(float(v)) for v in plan.positions[i]]
                   + [repr(float(v)) for v in plan.quaternions[i]] + [repr(float(yaw[i]))])
    return buf.getvalue()


def _identity(ident: Any) -> Optional[Dict[str, str]]:
    return None if ident is None else {'name': ident.name, 'sha256': ident.sha256}


def plan_dict(plan: ScanPlan, cell: Optional[CellLayout] = None) -> Dict[str, Any]:
    """Plan as a JSON-serialisable dict (SI units, workpiece frame).

    Per pose: ``position`` (m), ``quaternion`` (x, y, z, w), ``positioner_yaw`` (rad: the
    plan's, or the cell's home angle), ``kind``, ``trigger``, ``ring``. Also method, the
    casing (its single cone, when it has one) and its identity, the cell the plan was made
    for (null: none) and the cell exported for, scanner, totals, rings, notes.

    :param plan: the plan.
    :param cell: the cell (default: the default cell).
    :returns: the dict.
    """
    cell = cell or default_cell()
    yaw = program_yaw(plan, cell)
    casing: Dict[str, Any] = {}
    if plan.casing is not None:
        try:
            cone = plan.casing.cone
            casing = {'bottom_radius': cone.bottom_radius, 'height': cone.height,
                      'cone_angle': cone.cone_angle, 'wall_thickness': cone.wall_thickness}
        except PlannerError:
            casing = {}
        casing['features'] = len(getattr(plan.casing, 'features', ()) or ())
        casing['identity'] = {**_identity(plan.casing.identity),
                              'source': plan.casing.identity.source}
        casing['mesh_file'] = str(getattr(plan.casing, 'path', '') or '')
    sc = plan.scanner
    return {
        'frame_id': plan.frame_id or str(getattr(plan.casing, 'frame_id', '') or 'workpiece'),
        'method': plan.method,
        'casing': casing,
        'cell': _identity(plan.cell),
        'exported_for_cell': _identity(cell.identity),
        'scanner': None if sc is None else {
            k: getattr(sc, k) for k in ('standoff', 'standoff_min', 'standoff_max',
                                        'field_width', 'field_height', 'fan_angle',
                                        'sector_angle', 'accuracy', 'point_rate')},
        'speed': plan.speed, 'adjust_time': plan.adjust_time,
        'scan_length': plan.scan_length, 'rise_length': plan.rise_length,
        'path_length': plan.path_length, 'posture_count': plan.posture_count,
        'estimated_duration': plan.estimated_duration,
        'transfer_length': plan.transfer_length, 'scan_length_eq2': plan.scan_length_eq2,
        'rings': [{'index': r.index, 'surface': r.surface, 'height': r.height,
                   'radius': r.radius, 'path_radius': r.path_radius,
                   'deflection_angle': r.deflection_angle, 'postures': r.postures,
                   'scan_length': r.scan_length, 'rise_length': r.rise_length,
                   'first_pose': r.first_pose, 'pose_count': r.pose_count,
                   'standoff': r.standoff}
                  for r in plan.rings],
        'poses': [{'position': [float(v) for v in plan.positions[i]],
                   'quaternion': [float(v) for v in plan.quaternions[i]],
                   'positioner_yaw': float(yaw[i]),
                   'kind': KIND_NAMES[int(plan.kinds[i])],
                   'trigger': bool(plan.trigger[i]), 'ring': int(plan.ring_index[i])}
                  for i in range(len(plan))],
        'notes': list(plan.notes),
    }


def poses_json(plan: ScanPlan, cell: Optional[CellLayout] = None) -> str:
    """Plan as JSON text (see :func:`plan_dict`).

    :param plan: the plan.
    :param cell: the cell (default: the default cell).
    :returns: JSON text.
    """
    return json.dumps(plan_dict(plan, cell), indent=1)


def write_plan(plan: ScanPlan, path: str, rapid: RapidOptions = RapidOptions(),
               cell: Optional[CellLayout] = None) -> str:
    """Write a plan to ``path``; the format follows the extension (.mod, .csv, .json).

    :param plan: the plan.
    :param path: output file.
    :param rapid: RAPID settings (``.mod``).
    :param cell: the cell the program is for (default: the default cell).
    :returns: the path written.
    :raises ExportError: on an unknown extension or an unwritable path.
    """
    ext = os.path.splitext(path)[1].lower()
    if ext in ('.mod', '.modx'):
        text = rapid_module(plan, cell, rapid)
    elif ext == '.csv':
        text = poses_csv(plan, cell)
    elif ext == '.json':
        text = poses_json(plan, cell)
    else:
        raise ExportError(f'unknown export format {ext!r} of {path}: use .mod, .csv or .json')
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise ExportError(f'export directory does not exist: {directory}')
    try:
        with open(path, 'w', encoding='ascii', newline='') as handle:
            handle.write(text)
    except OSError as exc:
        raise ExportError(f'cannot write {path}: {exc}') from exc
    return path
