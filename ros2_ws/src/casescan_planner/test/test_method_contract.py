"""Contract of every registered planning method (entry points ``casescan_planner.methods``).

Each method installed in this environment plans the paper casing (features on, both walls)
with its default options, and the plan is held to the same invariants, each checked by an
oracle of its own that does not use the planner's code:

* **band**: every laser ray of every scan move (a 7 x 7 grid over the whole pyramidal
  field, at the start, middle and end of the move) meets the ring's wall with its depth
  along the viewing axis inside ``[standoff_min, standoff_max]``; the wall is found by
  marching along the ray and bisecting the sign change of ``hypot(x, y) - r(z)``, not by
  :mod:`casescan_planner.core.check`'s closed form;
* **facing**: the scanner is on the free side of its wall, the central ray meets the wall
  within 20 deg of its normal, scan moves keep their orientation, posture adjustments turn
  by at most the ring's deflection angle and the positioner never turns during a scan move;
* **totals**: the scan, rise and transfer lengths, Q (Eq. 14), N (Eq. 15, and
  ``n_i = ceil(2 pi / gamma_i)``) and T = Q / v + N t (Eq. 18) recomputed from the poses;
* **cell**: a method that says its plans are verified for the cell (``cell_verified``)
  passes the registered cell check's ``verify_plan``.

``test_invariants_catch_broken_plans`` shows each oracle failing on a plan broken on purpose.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from casescan_planner.core import transforms as tf
from casescan_planner.core.casing import paper_casing
from casescan_planner.core.methods import (cell_check_providers, get_method, make_cell_check,
                                           method_names)
from casescan_planner.core.plan import PlanOptions, paper_options, plan_scan
from casescan_planner.core.scanner import paper_scanner

CASING = paper_casing(with_features=True)
SCANNER = paper_scanner()
# kinds as the message defines them (ScanPlan.KIND_*), written out: an independent oracle
SCAN, ADJUST, RISE, APPROACH, RETREAT = 0, 1, 2, 3, 4
FACING_LIMIT = math.radians(20.0)


# ---------------------------------------------------------------------- oracles
def _wall(plan, surface):
    """Radius function r(z) of a wall of the plan's casing (the nominal cone)."""
    cone = plan.casing.cone
    t = math.tan(cone.cone_angle)
    r0 = cone.bottom_radius - (0.0 if surface == 'outer'
                               else cone.wall_thickness / math.cos(cone.cone_angle))
    return lambda z: r0 + t * z


def _first_crossing(origins, dirs, radius, sign, t_max=0.6, step=0.002):
    """Distance to the first sign change of ``sign * (hypot(x, y) - r(z))`` along rays.

    March in ``step`` and bisect the bracket 40 times. ``sign`` = +1 for a scanner outside
    the wall (outer), -1 inside (inner). NaN where no crossing before ``t_max``.
    """
    def g(t):
        p = origins + t[:, None] * dirs
        return sign * (np.hypot(p[:, 0], p[:, 1]) - radius(p[:, 2]))

    n = len(origins)
    lo = np.zeros(n)
    found = np.zeros(n, bool)
    t_hit = np.full(n, np.nan)
    prev = g(lo)
    for t in np.arange(step, t_max + step, step):
        cur = g(np.full(n, t))
        new = ~found & (prev > 0) & (cur <= 0)
        t_hit[new] = t
        found |= new
        lo = np.where(found, lo, t)
        prev = cur
    a, b = t_hit - step, t_hit.copy()
    ok = found
    for _ in range(40):
        m = 0.5 * (a + b)
        gm = np.where(ok, g(np.where(ok, m, 0.0)), 0.0)
        a = np.where(ok & (gm > 0), m, a)
        b = np.where(ok & (gm <= 0), m, b)
    return np.where(ok, 0.5 * (a + b), np.nan)


def _turn(q0, q1):
    """Rotation angle between two unit quaternions, rad (well conditioned near 0)."""
    d = q1 - q0 if float(q0 @ q1) >= 0.0 else q1 + q0
    return 4.0 * math.asin(min(1.0, float(np.linalg.norm(d)) / 2.0))


def _scan_moves(plan):
    return [i for i in range(1, len(plan)) if int(plan.kinds[i]) == SCAN]


def _ring_surface(plan, i):
    return plan.rings[int(plan.ring_index[i])].surface


def band_problems(plan, grid=7):
    """Rays of the scan moves whose wall hit is outside the depth band (or missing)."""
    sc = plan.scanner
    u = np.linspace(-1.0, 1.0, grid)
    U, V = np.meshgrid(u, u)
    d_s = np.column_stack([U.ravel() * math.tan(sc.fan_angle / 2),
                           V.ravel() * math.tan(sc.sector_angle / 2),
                           np.ones(U.size)])
    d_s /= np.linalg.norm(d_s, axis=1, keepdims=True)
    out = []
    for surface in ('outer', 'inner'):
        moves = [i for i in _scan_moves(plan) if _ring_surface(plan, i) == surface]
        if not moves:
            continue
        idx = np.array(moves)
        R = tf.matrix_from_quat(plan.quaternions[idx])                 # (M, 3, 3)
        p0, p1 = plan.positions[idx - 1], plan.positions[idx]
        for w in (0.0, 0.5, 1.0):
            o = p0 + w * (p1 - p0)
            dirs = np.einsum('mij,rj->mri', R, d_s).reshape(-1, 3)
            orig = np.repeat(o, len(d_s), axis=0)
            t = _first_crossing(orig, dirs, _wall(plan, surface),
                                1.0 if surface == 'outer' else -1.0)
            depth = (t[:, None] * dirs).reshape(len(idx), len(d_s), 3)
            z = np.einsum('mrk,mk->mr', depth, R[:, :, 2])                # along view axis
            bad = ~np.isfinite(z) | (z < sc.standoff_min - 1e-6) | (z > sc.standoff_max + 1e-6)
            for m in np.flatnonzero(bad.any(axis=1)):
                zz = z[m][np.isfinite(z[m])]
                out.append(f'scan move into pose {idx[m]} ({surface}) at {w:.1f}: depth '
                           f'{zz.min() if zz.size else math.nan:.4f}-'
                           f'{zz.max() if zz.size else math.nan:.4f} m, '
                           f'{int(np.sum(~np.isfinite(z[m])))} rays miss')
    return out


def facing_problems(plan):
    """Poses not facing their wall, scan moves that turn, adjustments beyond gamma."""
    out = []
    moves = _scan_moves(plan)
    R = tf.matrix_from_quat(plan.quaternions)
    for i in moves:
        surface = _ring_surface(plan, i)
        radius = _wall(plan, surface)
        sign = 1.0 if surface == 'outer' else -1.0
        for p in (plan.positions[i - 1], plan.positions[i]):
            if sign * (math.hypot(p[0], p[1]) - radius(p[2])) <= 0.0:
                out.append(f'pose {i}: scanner not on the free side of the {surface} wall')
        z = R[i][:, 2]
        t = _first_crossing(plan.positions[i][None], z[None], radius, sign)[0]
        if not np.isfinite(t):
            out.append(f'pose {i}: the viewing axis misses the {surface} wall')
            continue
        hit = plan.positions[i] + t * z
        phi = math.atan2(hit[1], hit[0])
        beta = plan.casing.cone.cone_angle
        n_out = np.array([math.cos(beta) * math.cos(phi), math.cos(beta) * math.sin(phi),
                          -math.sin(beta)])                  # out of the outer wall
        n_free = n_out if surface == 'outer' else -n_out
        if float(-z @ n_free) < math.cos(FACING_LIMIT):
            out.append(f'pose {i}: viewing axis {math.degrees(math.acos(-z @ n_free)):.1f} '
                       f'deg from the {surface} wall normal')
        turn = math.degrees(_turn(plan.quaternions[i - 1], plan.quaternions[i]))
        if turn > 1e-6:
            out.append(f'scan move into pose {i} turns the scanner by {turn:.6f} deg')
    for i in range(1, len(plan)):
        if int(plan.kinds[i]) != ADJUST:
            continue
        gamma = plan.rings[int(plan.ring_index[i])].deflection_angle
        turn = _turn(plan.quaternions[i - 1], plan.quaternions[i])
        if turn > gamma + 1e-9:
            out.append(f'posture adjustment into pose {i} turns {math.degrees(turn):.3f} deg '
                       f'> gamma {math.degrees(gamma):.3f} deg')
    if plan.positioner_yaw is not None:
        yaw = np.asarray(plan.positioner_yaw, float)
        for i in moves:
            if abs(yaw[i] - yaw[i - 1]) > 1e-12:
                out.append(f'the positioner turns during the scan move into pose {i}')
    return out


def totals_problems(plan):
    """Totals that do not follow from the poses (Eq. 14, 15, 18)."""
    seg = np.r_[0.0, np.linalg.norm(np.diff(plan.positions, axis=0), axis=1)]
    kinds = np.asarray(plan.kinds).astype(int)
    scan = float(seg[kinds == SCAN].sum())
    rise = float(seg[kinds == RISE].sum())
    transfer = float(seg[(kinds == APPROACH) | (kinds == RETREAT)].sum())
    n_adjust = int(np.count_nonzero(kinds == ADJUST))
    q = scan + rise
    want = {'scan_length': scan, 'rise_length': rise, 'transfer_length': transfer,
            'path_length (Eq. 14)': q, 'posture_count (Eq. 15)': n_adjust,
            'estimated_duration (Eq. 18)': q / plan.speed + n_adjust * plan.adjust_time}
    got = {'scan_length': plan.scan_length, 'rise_length': plan.rise_length,
           'transfer_length': plan.transfer_length, 'path_length (Eq. 14)': plan.path_length,
           'posture_count (Eq. 15)': plan.posture_count,
           'estimated_duration (Eq. 18)': plan.estimated_duration}
    out = [f'{k}: plan says {got[k]}, the poses give {v}' for k, v in want.items()
           if not math.isclose(got[k], v, rel_tol=1e-9, abs_tol=1e-9)]
    ring_of = np.asarray(plan.ring_index)
    for r in plan.rings:
        mine = ring_of == r.index
        n = int(np.count_nonzero(mine & (kinds == ADJUST)))
        length = float(seg[mine & (kinds == SCAN)].sum())
        if n != r.postures or n != math.ceil(2 * math.pi / r.deflection_angle - 1e-9):
            out.append(f'ring {r.index}: {n} adjustments, postures {r.postures}, '
                       f'ceil(2 pi / gamma) = {math.ceil(2 * math.pi / r.deflection_angle)}')
        if not math.isclose(length, r.scan_length, rel_tol=1e-9, abs_tol=1e-9):
            out.append(f'ring {r.index}: scan length {r.scan_length} vs poses {length}')
    if not np.array_equal(np.asarray(plan.trigger, bool), kinds == SCAN):
        out.append('trigger is not high exactly on the scan moves')
    if kinds[0] != APPROACH:
        out.append(f'pose 0 is kind {kinds[0]}, not an approach')
    norms = np.linalg.norm(plan.quaternions, axis=1)
    if not (np.allclose(norms, 1.0, atol=1e-9) and np.all(plan.quaternions[:, 3] >= 0.0)):
        out.append('quaternions are not unit with w >= 0')
    return out


# ---------------------------------------------------------------------- the contract
@pytest.fixture(scope='module')
def cell():
    """The registered cell check of the default cell for the casing (when installed)."""
    if not cell_check_providers():
        yield None
        return
    check = make_cell_check(CASING)
    yield check
    check.close()


@pytest.fixture(scope='module', params=method_names())
def planned(request, cell):
    """``(method, plan)`` of every registered method, default options, both walls."""
    method = get_method(request.param)
    if method.needs_cell and cell is None:
        pytest.skip(f'method {method.name!r} needs a cell check and none is registered')
    plan = plan_scan(CASING, SCANNER, PlanOptions(method=method.name, surfaces='both'),
                     cell_check=cell)
    return method, plan


def test_every_registered_method_is_loaded():
    names = method_names()
    assert {'paper', 'model'} <= set(names)
    for name in names:
        method = get_method(name)
        assert method.name == name and method.summary
        method.options_type()                    # defaults are valid options


def test_plan_is_the_methods(planned):
    method, plan = planned
    assert plan.method == method.name
    n = len(plan)
    assert plan.positions.shape == (n, 3) and plan.quaternions.shape == (n, 4)
    assert len(plan.kinds) == len(plan.trigger) == len(plan.ring_index) == n
    assert {r.surface for r in plan.rings} == {'outer', 'inner'}
    if plan.positioner_yaw is not None:
        assert np.asarray(plan.positioner_yaw).shape == (n,)
        assert np.all(np.isfinite(plan.positioner_yaw))


def test_scan_moves_in_band(planned):
    assert band_problems(planned[1]) == []


def test_poses_face_the_wall(planned):
    assert facing_problems(planned[1]) == []


def test_totals_follow_from_the_poses(planned):
    assert totals_problems(planned[1]) == []


def test_verified_for_the_cell(planned, cell):
    method, plan = planned
    if not method.cell_verified:
        pytest.skip(f'method {method.name!r} does not plan for a cell')
    check = cell.verify_plan(plan)
    assert check.ok, check.failures[:10]
    assert check.samples > len(plan)


def test_invariants_catch_broken_plans():
    """Each oracle flags a plan broken on purpose (so the contract can fail)."""
    plan = plan_scan(CASING, SCANNER, paper_options(4, surfaces='both'))
    assert band_problems(plan) == facing_problems(plan) == totals_problems(plan) == []
    i = _scan_moves(plan)[5]
    # a scan pose 0.15 m farther from the wall: the field leaves the band
    pos = plan.positions.copy()
    R = tf.matrix_from_quat(plan.quaternions[i])
    pos[i] -= 0.15 * R[:, 2]
    assert any(f'pose {i} ' in p for p in band_problems(replace(plan, positions=pos)))
    # a scan pose turned 90 deg about its travel direction: it no longer faces the wall
    quat = plan.quaternions.copy()
    quat[i] = tf.quat_from_matrix(R @ tf.rot_x(math.pi / 2))
    turned = replace(plan, quaternions=quat)
    assert any(f'pose {i}:' in p for p in facing_problems(turned))
    # a positioner that turns during a scan move
    yaw = np.zeros(len(plan))
    yaw[i:] = 0.1
    moving = replace(plan, positioner_yaw=yaw)
    assert any('positioner turns' in p for p in facing_problems(moving))
    # totals off by 1 % / one posture
    assert any('Eq. 14' in p for p in totals_problems(replace(
        plan, path_length=plan.path_length * 1.01)))
    assert any('Eq. 15' in p for p in totals_problems(replace(
        plan, posture_count=plan.posture_count + 1)))
    assert any('Eq. 18' in p for p in totals_problems(replace(
        plan, estimated_duration=plan.estimated_duration + 1.0)))
