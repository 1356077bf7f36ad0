"""Tests of casescan_planner.conversions: message constants and the plan decoder."""
import pytest
from casescan_msgs.msg import ScanPlan as ScanPlanMsg
from casescan_msgs.msg import ScanRing

from casescan_planner.core.kinds import SURFACES, SegmentKind, surface_code, surface_name
from casescan_planner.errors import PlannerError


def _constants(msg_class: type, prefix: str) -> dict:
    """Constants ``PREFIX_*`` of a generated rclpy message class, by name without prefix."""
    meta = type(msg_class)
    return {name[len(prefix):]: getattr(msg_class, name) for name in dir(meta)
            if name.startswith(prefix)}


def test_message_kind_constants_are_the_core_segment_kinds():
    assert _constants(ScanPlanMsg, 'KIND_') == {k.name: int(k) for k in SegmentKind}


def test_message_surface_constants_are_the_core_surfaces():
    assert _constants(ScanRing, 'SURFACE_') == {s.upper(): k for k, s in enumerate(SURFACES)}
    for name in SURFACES:
        assert surface_name(surface_code(name)) == name


def test_unknown_surfaces_are_refused():
    with pytest.raises(PlannerError, match='surface code'):
        surface_name(2)
    with pytest.raises(PlannerError, match='surface must be one of'):
        surface_code('top')
