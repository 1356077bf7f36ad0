"""Laser line scanner model (MetraSCAN 3D class), paper Table 1 and section 3.2.

Scanner optical frame: origin at the scanner TCP (the virtual apex of the laser fan), z along
the viewing direction (toward the surface), x across the transverse field (the 0.25 m /
``fan_angle`` direction, = direction of travel of the scan moves), y = z x x along the
vertical field (0.275 m / ``sector_angle``, the casing generatrix).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

from casescan_planner.errors import ScannerError


@dataclass(frozen=True)
class ScannerModel:
    """Scanner parameters in SI units (fields of ``casescan_msgs/ScannerModel``).

    :param standoff: best working distance AW along the viewing axis, m [0.30].
    :param standoff_min: nearest measurable distance along a laser ray, m [0.20].
    :param standoff_max: farthest measurable distance along a laser ray, m [0.40].
    :param field_width: transverse field width at the standoff, m [0.25].
    :param field_height: vertical field height at the standoff (along the generatrix), m
        [0.275]; it sets the ring pitch (paper Eq. 3, 11).
    :param fan_angle: transverse fan angle alpha, rad [45 deg].
    :param sector_angle: vertical sector angle theta, rad [50 deg].
    :param accuracy: measurement noise, 1 sigma along the ray, m [3e-5].
    :param point_rate: measurements per second, 1/s [480000].
    :raises ScannerError: (from :meth:`validate`, called on construction) on a
        non-finite, non-positive or inconsistent value.
    """

    standoff: float = 0.30
    standoff_min: float = 0.20
    standoff_max: float = 0.40
    field_width: float = 0.25
    field_height: float = 0.275
    fan_angle: float = math.radians(45.0)
    sector_angle: float = math.radians(50.0)
    accuracy: float = 3e-5
    point_rate: float = 480000.0

    def __post_init__(self) -> None:
        """Validate on construction."""
        self.validate()

    def validate(self) -> None:
        """Check every field.

        :raises ScannerError: with a message naming the field, its value and the allowed
            range.
        """
        for name in ('standoff', 'standoff_min', 'standoff_max', 'field_width',
                     'field_height', 'fan_angle', 'sector_angle', 'accuracy', 'point_rate'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ScannerError(f'scanner.{name} must be a finite number, got {value!r}')
            if value <= 0.0 and name != 'accuracy':
                raise ScannerError(f'scanner.{name} must be > 0, got {value}')
        if self.accuracy < 0.0:
            raise ScannerError(f'scanner.accuracy must be >= 0, got {self.accuracy}')
        if not self.standoff_min < self.standoff < self.standoff_max:
            raise ScannerError(
                'scanner.standoff must lie strictly inside its band: need standoff_min < '
                f'standoff < standoff_max, got {self.standoff_min} < {self.standoff} < '
                f'{self.standoff_max}')
        if self.standoff_max > 5.0:
            raise ScannerError(f'scanner.standoff_max must be <= 5 m, got {self.standoff_max}')
        for name in ('fan_angle', 'sector_angle'):
            value = getattr(self, name)
            if value >= math.radians(170.0):
                raise ScannerError(f'scanner.{name} must be < 170 deg (2.967 rad), got '
                                   f'{value} rad')
        for name in ('field_width', 'field_height'):
            value = getattr(self, name)
            if value > 4.0 * self.standoff_max:
                raise ScannerError(f'scanner.{name} = {value} m is implausibly large for '
                                   f'standoff_max {self.standoff_max} m')


def paper_scanner() -> ScannerModel:
    """Return the scanner of the paper (Table 1, section 3.2): MetraSCAN 3D.

    :returns: standoff 0.30 m in a 0.20-0.40 m band, field 0.25 m x 0.275 m, fan 45 deg,
        sector 50 deg, 0.03 mm accuracy, 480,000 points/s.
    """
    return ScannerModel()


@dataclass(frozen=True)
class ScannerBody:
    """The scanner's housing as a box behind its TCP, scanner optical frame, m.

    The box spans ``x`` in ``[-size[0] / 2, size[0] / 2]`` (direction of travel), ``y`` in
    ``[-size[1] / 2, size[1] / 2]`` and ``z`` in ``[-size[2], 0]`` (behind the TCP, the
    fan's apex, away from the surface). The simulator's collision model of the scanner
    (``casescan_scanner_sim.core.robot_model.SCANNER_BODY_SIZE``) is this size.

    :param size: ``(x, y, z)`` extents, m [0.30, 0.15, 0.10].
    :raises ScannerError: on a non-positive or non-finite size.
    """

    size: Tuple[float, float, float] = (0.30, 0.15, 0.10)

    def __post_init__(self) -> None:
        """Validate the size."""
        ok = len(self.size) == 3 and all(isinstance(v, (int, float)) and math.isfinite(v)
                                         and 0.0 < v <= 5.0 for v in self.size)
        if not ok:
            raise ScannerError(f'scanner body size must be three lengths in (0, 5] m, got '
                               f'{self.size!r}')


#: The scanner housing of the paper's set-up (MetraSCAN-class head on its bracket).
SCANNER_BODY = ScannerBody()
