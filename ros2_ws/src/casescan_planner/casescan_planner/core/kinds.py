"""Codes shared by plans, messages, the simulator and the report (defined here only).

- :class:`SegmentKind`: the kind of the motion into a plan pose, the values of
  ``casescan_msgs/ScanPlan`` ``KIND_*`` (``casescan_planner/test/test_conversions.py``
  checks that they agree, and those of ``ScanRing`` ``SURFACE_*``).
- :data:`SURFACES`: the walls of a casing; :data:`RING_SURFACES` adds ``'face'`` (radial
  faces: flanges, steps, end rims); the position of a name is its
  ``casescan_msgs/ScanRing`` ``SURFACE_*`` code.
- :data:`PLAN_SURFACE_CHOICES`: what a plan may scan (``plan.surfaces``).
"""
from __future__ import annotations

from enum import IntEnum
from typing import Dict, Tuple

from casescan_planner.errors import PlannerError


class SegmentKind(IntEnum):
    """Kind of the motion into a plan pose (``ScanPlan.segment_kinds``, ``ScanPlan.KIND_*``).

    Members are ints, so they compare with and fill numpy arrays directly
    (``plan.kinds == SegmentKind.SCAN``).
    """

    #: linear scan move at the plan's speed, trigger high
    SCAN = 0
    #: posture adjustment: rotation in place by the ring's adjust angle
    ADJUST = 1
    #: transit from one ring to the next along the generatrix (Eq. 12)
    RISE = 2
    #: transit toward the first pose of a set of rings
    APPROACH = 3
    #: transit away from the last pose of a set of rings
    RETREAT = 4


#: The members under their own names (``from casescan_planner.core.kinds import SCAN``).
SCAN, ADJUST, RISE, APPROACH, RETREAT = SegmentKind

#: Lower-case name of each kind (``{0: 'scan', ...}``), as exports and reports print it.
KIND_NAMES: Dict[int, str] = {int(k): k.name.lower() for k in SegmentKind}

#: Walls of a casing; ``SURFACES.index(name)`` is the ``ScanRing.SURFACE_*`` code.
SURFACES: Tuple[str, ...] = ('outer', 'inner')

#: Values of a "which walls" option (the reach study, coverage estimates: walls only).
SURFACE_CHOICES: Tuple[str, ...] = SURFACES + ('both',)

#: What a ring scans: a wall or a radial face; ``RING_SURFACES.index(name)`` is the
#: ``ScanRing.SURFACE_*`` code.
RING_SURFACES: Tuple[str, ...] = SURFACES + ('face',)

#: Values of the planner's ``plan.surfaces`` and the session's ``surfaces``: a wall, both
#: walls, the radial faces only, or everything (both walls and the faces).
PLAN_SURFACE_CHOICES: Tuple[str, ...] = SURFACE_CHOICES + ('faces', 'all')


def planned_surfaces(choice: str) -> Tuple[Tuple[str, ...], bool]:
    """Walls and whether faces are planned for a value of :data:`PLAN_SURFACE_CHOICES`.

    :param choice: e.g. ``'both'`` or ``'all'``.
    :returns: ``(walls, faces)``, e.g. ``(('outer', 'inner'), True)`` for ``'all'``.
    :raises PlannerError: for another value.
    """
    if choice not in PLAN_SURFACE_CHOICES:
        raise PlannerError(f'surfaces must be one of {PLAN_SURFACE_CHOICES}, got {choice!r}')
    if choice in SURFACES:
        return (choice,), False
    if choice == 'faces':
        return (), True
    return SURFACES, choice == 'all'


def surface_code(name: str) -> int:
    """Return the ``ScanRing.SURFACE_*`` code of a ring surface name.

    :param name: ``'outer'``, ``'inner'`` or ``'face'``.
    :returns: 0 (outer), 1 (inner) or 2 (face).
    :raises PlannerError: for another name.
    """
    if name not in RING_SURFACES:
        raise PlannerError(f'surface must be one of {RING_SURFACES}, got {name!r}')
    return RING_SURFACES.index(name)


def surface_name(code: int) -> str:
    """Return the ring surface name of a ``ScanRing.SURFACE_*`` code.

    :param code: 0 (outer), 1 (inner) or 2 (face).
    :returns: the name.
    :raises PlannerError: for another code.
    """
    if not 0 <= int(code) < len(RING_SURFACES):
        raise PlannerError(f'surface code must be one of {list(range(len(RING_SURFACES)))} '
                           f'({", ".join(RING_SURFACES)}), got {code!r}')
    return RING_SURFACES[int(code)]
