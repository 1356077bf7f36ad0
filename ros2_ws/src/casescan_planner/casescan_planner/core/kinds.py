"""Codes shared by plans, messages, the simulator and the report (defined here only).

- :class:`SegmentKind`: the kind of the motion into a plan pose, the values of
  ``casescan_msgs/ScanPlan`` ``KIND_*`` (``casescan_planner/test/test_conversions.py``
  checks that they agree, and those of ``ScanRing`` ``SURFACE_*``).
- :data:`SURFACES`: the walls of a casing; the position of a name is its
  ``casescan_msgs/ScanRing`` ``SURFACE_*`` code.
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

#: Values of a "which walls" option (planner ``plan.surfaces``, session ``surfaces``).
SURFACE_CHOICES: Tuple[str, ...] = SURFACES + ('both',)


def surface_code(name: str) -> int:
    """Return the ``ScanRing.SURFACE_*`` code of a wall name.

    :param name: ``'outer'`` or ``'inner'``.
    :returns: 0 (outer) or 1 (inner).
    :raises PlannerError: for another name.
    """
    if name not in SURFACES:
        raise PlannerError(f'surface must be one of {SURFACES}, got {name!r}')
    return SURFACES.index(name)


def surface_name(code: int) -> str:
    """Return the wall name of a ``ScanRing.SURFACE_*`` code.

    :param code: 0 (outer) or 1 (inner).
    :returns: the name.
    :raises PlannerError: for another code.
    """
    if not 0 <= int(code) < len(SURFACES):
        raise PlannerError(f'surface code must be one of {list(range(len(SURFACES)))} '
                           f'({", ".join(SURFACES)}), got {code!r}')
    return SURFACES[int(code)]
