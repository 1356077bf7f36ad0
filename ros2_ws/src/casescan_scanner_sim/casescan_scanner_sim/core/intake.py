"""Which plans the simulator runs in its cell, and what it says about them (ROS-free).

The simulator runs a plan against the casing and with the scanner the plan names, in the
cell of its ``cell_file``. Per case:

* a plan made for a cell (its ``cell`` identity is set: method ``optimized``, whose poses
  and positioner yaws were chosen and verified for that cell) runs only in that cell: in
  another one (another hash) it is **refused** with both cells named. Re-verifying it here
  would only report the failures the executor reports anyway, after a partial scan: a plan
  has to be made for the cell it runs in;
* a plan not made for a cell (methods ``paper``, ``model``, hand-made plans: no positioner
  yaw chosen for a cell) runs in any cell; the turntable follows ``positioner.mode`` and the
  executor checks reach, contacts and tracking as it runs and reports them in the result;
* a plan that names no casing or no scanner is refused: the simulator measures the casing
  the plan was made for with the scanner it was made for, it does not guess; a casing the
  decoder cannot rebuild as it was (a mesh file changed since, see
  :func:`casescan_planner.conversions.casing_from_msg`) never gets here;
* a scanner the simulator cannot model is refused with the reason (the laser model's
  validation), and so is a simulator ``point_rate`` above the scanner's own rate.
"""
from __future__ import annotations

from typing import Any

from casescan_planner.core.cell import CellLayout


def plan_refusal(plan: Any, cell: CellLayout, point_rate: float) -> str:
    """Why the simulator does not run ``plan`` in ``cell`` ('' = it runs it).

    :param plan: the decoded plan (``casescan_planner.core.plan.ScanPlan``).
    :param cell: the simulator's cell.
    :param point_rate: the simulator's measurement rate, points/s.
    :returns: the reason, or ''.
    """
    if plan.casing is None:
        return ('the plan names no casing (ScanPlan.casing is empty): the simulator scans '
                'the casing a plan was made for; fill it '
                '(casescan_planner.conversions.casing_to_msg)')
    if plan.scanner is None:
        return ('the plan names no scanner model (ScanPlan.scanner is all zero): the '
                'simulator measures with the scanner a plan was made for; fill it '
                '(casescan_planner.conversions.scanner_to_msg)')
    if point_rate > float(plan.scanner.point_rate):
        return (f"the simulator's point_rate {point_rate:g} points/s is above the plan's "
                f'scanner rate {float(plan.scanner.point_rate):g} points/s: lower point_rate '
                'or plan with the scanner that measures that fast')
    made_for = getattr(plan, 'cell', None)
    here = cell.identity
    if made_for is not None and made_for.sha256 != here.sha256:
        return (f'the plan was made and verified for cell {made_for} and this simulator '
                f'runs cell {here}: its poses and positioner yaws were checked in that cell '
                'only. Plan again for this cell (planner cell_file = this simulator\'s '
                'cell_file) or run the simulator with the cell file of the plan')
    return ''


def cell_note(plan: Any, cell: CellLayout) -> str:
    """Return what the result says about the cell a plan ran in.

    :param plan: the plan (accepted by :func:`plan_refusal`).
    :param cell: the simulator's cell.
    :returns: one sentence.
    """
    if getattr(plan, 'cell', None) is None:
        return (f'plan not made for a cell (method {plan.method!r}): run in cell '
                f'{cell.identity}, reach, contacts and tracking checked as it ran')
    return f'run in cell {cell.identity}, the cell the plan was verified for'
