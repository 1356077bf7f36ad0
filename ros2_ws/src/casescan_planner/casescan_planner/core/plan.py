"""Scan plans: the paper's annular path (Eq. 2, 4, 14, 15, 18-20) as an ordered pose list.

Geometry of a ring (workpiece frame, m, rad). The scanner looks along the wall normal at the
standoff AW, so its path lies in the plane ``z_s = H_i - AW sin(beta)`` (outer; inner:
``+ AW sin(beta)``) on the offset circle of radius ``rho = R_i + AW cos(beta)`` (outer; inner:
``R_i - AW cos(beta)``). The ring is the regular ``n``-gon circumscribed about that circle,
``n = ceil(2 pi / gamma)`` (Eq. 4, 15): side ``k`` touches the circle at azimuth
``phi_k = 2 pi k / n`` (its midpoint, the standard position of Eq. 7) and is scanned with the
orientation of that standard position fixed (a linear move); at each vertex the scanner rotates
in place by ``2 pi / n <= gamma`` (a posture adjustment). The side length is exactly
``2 rho tan(pi / n)``, so the ring's scan length is ``2 n rho tan(pi / n)``; the paper's Eq. 2
approximation ``n (R_i + AW) tan(gamma)`` is reported beside it. Along a side the scanner
deflects at most ``pi / n <= gamma / 2`` from the standard position, inside the paper's
``gamma`` of Eq. 10, so every laser ray stays in the band (checked in 3D by
:mod:`casescan_planner.core.check`).

Pose sequence of a ring (each pose is where a motion ends; ``kinds[i]`` is the motion into
pose ``i``): start at the tangent point ``T_0`` of side 0 (reached by a RISE from the previous
ring's ``T_0``, a pure translation along the generatrix of length Eq. 12, or by an APPROACH),
SCAN half a side to vertex ``V_1``, ADJUST, SCAN to ``V_2``, ..., SCAN to ``V_0``, ADJUST back
to the orientation of side 0, SCAN the last half side to ``T_0``: ``n`` posture adjustments
and ``n`` sides per ring, ``2 n + 2`` poses. The vertex poses are the Eq. 19-20 composition
``rot(z, sum gamma_i) trans(...) P_0`` of the ring's start pose.

Plan order: outer rings bottom-up, then inner rings bottom-up (SPEC section 2, paper 3.2).
Before the first ring an APPROACH (from ``approach_distance`` behind the first pose along the
viewing axis, or from above the casing for an inner first ring); between the outer and the
inner set a RETREAT (back off, up above the top rim by ``transfer_clearance``) and an APPROACH
(over the rim and down inside); a RETREAT up and out at the end.

Scanner optical frame: z toward the surface along the wall normal, x = direction of travel
of the scan move (counter-clockwise about the workpiece z axis), y = z x x.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_planner.core.casing import ConeCasing, MeshCasing
from casescan_planner.core.cell import CellIdentity
from casescan_planner.core.meridian import Meridian, in_bore, transit
from casescan_planner.core.profile import WallProfile
from casescan_planner.core.ring_design import (DesignSettings, LeftOut, RingDesign,
                                               design_rings)
from casescan_planner.core.kinds import (ADJUST, APPROACH, PLAN_SURFACE_CHOICES, RETREAT, RISE,
                                         SCAN, planned_surfaces)
from casescan_planner.core.methods import get_method, make_cell_check, method_names
from casescan_planner.core.methods import method_options as method_options_of
from casescan_planner.core.rings import RingLayout, ceil_count, ring_layout
from casescan_planner.core.scanner import ScannerModel
from casescan_planner.errors import PlannerError, PlanningError

if TYPE_CHECKING:  # pragma: no cover
    from casescan_planner.core.cell_check import CellCheck

#: Values of ``PlanOptions.ring_standoff``.
RING_STANDOFF_CHOICES = ('auto', 'optimal', 'fixed')

#: The paper's deflection angles (deg) of Tables 3 (before compensation) and 4 (after).
PAPER_GAMMAS_DEG = {3: (5.8, 6.2, 6.7), 4: (5.5, 6.0, 6.5)}

Casing = Union[ConeCasing, MeshCasing]


@dataclass(frozen=True)
class PlanOptions:
    """Options of :func:`plan_scan` (SI units).

    :param method: planning method, the name of a registered method
        (:func:`.methods.method_names`: ``'paper'``, ``'model'``, ``'optimized'`` with the
        simulator installed).
    :param deflection_angles: method ``'paper'``: gamma per ring, rad; one per ring of a
        surface (used for every planned surface), one per planned ring (outer then inner),
        or a single angle for every ring.
    :param deflection_margin: method ``'model'``: subtracted from the Eq. 10 gamma_max, rad.
    :param compensate_overlap: apply Eq. 16-17.
    :param surfaces: ``'outer'``, ``'inner'``, ``'both'`` (walls), ``'faces'`` (the radial
        faces: flanges, steps, end rims) or ``'all'`` (both walls and the faces).
    :param speed: linear scanning speed v, m/s.
    :param adjust_time: duration of one posture adjustment t, s.
    :param approach_distance: approach / retreat distance behind the first / last pose along
        the viewing axis, m.
    :param transfer_clearance: height of transfers above the top rim, m.
    :param min_inner_path_radius: inner rings: smallest allowed distance of the scanner path
        from the casing axis, m (room for the scanner body and the arm).
    :param check_band: verify in 3D that every laser ray of every scan move hits the wall
        inside the standoff band (:func:`casescan_planner.core.check.check_band`).
    :param ring_standoff: methods ``'model'`` and ``'optimized'``: ``'optimal'`` (each
        ring's standoff and the ring pitch of each section chosen for the shortest Eq. 18
        time, :mod:`.ring_design`), ``'fixed'`` (the scanner's standoff and Eq. 11 rings,
        the paper's model; single-cone casings without faces keep the paper's layout) or
        ``'auto'`` (``'fixed'`` for the paper's parametric cone without faces, so its
        plans and results stay the paper's; ``'optimal'`` for everything else).
    :param standoff_range: ``(lo, hi)`` standoffs the ring design may use, m; 0 = derived
        from the scanner (:func:`.ring_design.standoff_limits`).
    :param ring_overlap: fraction of the field height that neighbouring rings of a section
        share (and face footprints give up at each end), ``[0, 0.5)``.
    :param min_point_density: the ring design keeps the mean point density on the surface
        at least this, points per m^2, from the scanner's ``point_rate`` (0 = no limit).
        2.3e6 is where the inner wall of the paper casing reached 99.99 % in the full
        simulation at 60,000 points/s (``docs/coverage_study.md``, standoff 0.27 m).
    :param max_postures: refuse a plan that needs more posture adjustments than this,
        naming the sections that need them (0 = no limit).
    :param body_clearance: distance the scanner body keeps from the part and its support in
        the ring design and the transits, m.
    """

    method: str = 'paper'
    deflection_angles: Tuple[float, ...] = tuple(math.radians(g) for g in PAPER_GAMMAS_DEG[4])
    deflection_margin: float = 0.0
    compensate_overlap: bool = True
    surfaces: str = 'outer'
    speed: float = 0.04
    adjust_time: float = 0.5
    approach_distance: float = 0.15
    transfer_clearance: float = 0.25
    min_inner_path_radius: float = 0.05
    check_band: bool = True
    ring_standoff: str = 'auto'
    standoff_range: Tuple[float, float] = (0.0, 0.0)
    ring_overlap: float = 0.1
    min_point_density: float = 2.3e6
    max_postures: int = 0
    body_clearance: float = 0.02

    def validate(self) -> None:
        """Check the options.

        :raises PlanningError: naming the bad option and what is allowed.
        """
        if self.method not in method_names():
            get_method(self.method)             # raises, listing the registered methods
        if self.surfaces not in PLAN_SURFACE_CHOICES:
            raise PlanningError(f'plan.surfaces must be one of {PLAN_SURFACE_CHOICES}, got '
                                f'{self.surfaces!r}')
        if self.ring_standoff not in RING_STANDOFF_CHOICES:
            raise PlanningError(f'plan.ring_standoff must be one of {RING_STANDOFF_CHOICES}, '
                                f'got {self.ring_standoff!r}')
        rng = tuple(self.standoff_range)
        if len(rng) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v)
                                    and 0.0 <= v <= 5.0 for v in rng):
            raise PlanningError('plan.standoff_range must be two standoffs in [0, 5] m (0 = '
                                f'derived from the scanner), got {self.standoff_range!r}')
        if isinstance(self.max_postures, bool) or not isinstance(self.max_postures, int) \
                or not 0 <= self.max_postures <= 1_000_000:
            raise PlanningError('plan.max_postures must be an integer in [0, 1000000] (0 = no '
                                f'limit), got {self.max_postures!r}')
        for name, lo, hi in (('speed', 1e-4, 2.0), ('adjust_time', 0.0, 60.0),
                             ('deflection_margin', 0.0, math.radians(30.0)),
                             ('approach_distance', 0.0, 2.0), ('transfer_clearance', 0.0, 5.0),
                             ('min_inner_path_radius', 0.0, 5.0),
                             ('ring_overlap', 0.0, 0.49), ('min_point_density', 0.0, 1e12),
                             ('body_clearance', 0.0, 0.5)):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise PlanningError(f'{name} must be a finite number, got {value!r}')
            if not lo <= value <= hi:
                raise PlanningError(f'{name} must be in [{lo}, {hi}], got {value}')
        for g in self.deflection_angles:
            if not isinstance(g, (int, float)) or not math.isfinite(g):
                raise PlanningError(f'plan.deflection_angles must be finite numbers, got {g!r}')
            if not math.radians(0.1) <= g <= math.radians(90.0):
                raise PlanningError('plan.deflection_angles must each be in [0.1, 90] deg = '
                                    f'[0.001745, 1.5708] rad, got {g} rad '
                                    f'({math.degrees(g):.3f} deg)')


def paper_options(table: int = 4, **overrides: object) -> PlanOptions:
    """Options reproducing the paper's Table 3 (before) or Table 4 (after compensation).

    :param table: 3 or 4.
    :param overrides: further :class:`PlanOptions` fields.
    :returns: method ``'paper'``, the printed gammas, compensation off (3) or on (4),
        v = 0.04 m/s, t = 0.5 s, outer wall.
    :raises PlanningError: on another table number.
    """
    if table not in PAPER_GAMMAS_DEG:
        raise PlanningError(f'paper table must be 3 or 4, got {table!r}')
    opts = PlanOptions(method='paper',
                       deflection_angles=tuple(math.radians(g) for g in PAPER_GAMMAS_DEG[table]),
                       compensate_overlap=(table == 4), surfaces='outer', speed=0.04,
                       adjust_time=0.5)
    return replace(opts, **overrides) if overrides else opts


@dataclass
class Ring:
    """One ring of the plan (fields of ``casescan_msgs/ScanRing`` plus planning detail).

    :param index: ring number in scan order, 0-based.
    :param surface: ``'outer'`` or ``'inner'``.
    :param height: wall line height H_i (or H_iv), m.
    :param radius: wall radius at that height (R_i or R_iv), m.
    :param path_radius: radius of the offset circle the polygon is circumscribed about,
        ``radius +/- standoff cos(beta)``, m (horizontal, at the scanner's height).
    :param deflection_angle: gamma of the ring (the method's value), rad.
    :param postures: n = ceil(2 pi / gamma) posture adjustments = polygon sides.
    :param scan_length: exact scan length of the polygon, ``2 n rho tan(pi / n)``, m.
    :param rise_length: rise into this ring along the generatrix (Eq. 12), m; 0 first.
    :param first_pose: index of the ring's first pose in the plan.
    :param pose_count: number of poses of the ring.
    :param scanner_height: z of the scanner path, m.
    :param adjust_angle: rotation of each posture adjustment, ``2 pi / n``, rad.
    :param gamma_max: the largest gamma of the field model for this ring (Eq. 10), rad.
    :param scan_length_eq2: the paper's Eq. 2, ``n (R_i +/- AW) tan(gamma)``, m.
    :param standoff: viewing distance AW of this ring along the wall normal, m (rings of
        one plan may differ; 0: not known, e.g. a hand-made plan message).
    :param segment: index of the profile segment the ring scans (``casing.profile``); -1:
        the casing's single cone (the paper's rings).
    :param section: name of the section it belongs to ('' for the paper's rings).
    """

    index: int
    surface: str
    height: float
    radius: float
    path_radius: float
    deflection_angle: float
    postures: int
    scan_length: float
    rise_length: float
    first_pose: int
    pose_count: int
    scanner_height: float = 0.0
    adjust_angle: float = 0.0
    gamma_max: float = 0.0
    scan_length_eq2: float = 0.0
    standoff: float = 0.0
    segment: int = -1
    section: str = ''

    @property
    def view(self) -> Tuple[float, float]:
        """Viewing direction ``(d_r, d_z)`` in the meridian plane of the ring's start pose."""
        if self.standoff <= 0.0:
            return (math.nan, math.nan)
        return ((self.radius - self.path_radius) / self.standoff,
                (self.height - self.scanner_height) / self.standoff)


@dataclass
class ScanPlan:
    """A complete scan plan in the workpiece frame.

    :param positions: ``(N, 3)`` scanner TCP positions, m.
    :param quaternions: ``(N, 4)`` scanner orientations (x, y, z, w), ``w >= 0``.
    :param kinds: ``(N,)`` uint8 kind of the motion into each pose (SCAN, ADJUST, RISE,
        APPROACH, RETREAT); pose 0 is APPROACH.
    :param trigger: ``(N,)`` bool, scanner trigger high during the motion into the pose.
    :param ring_index: ``(N,)`` int, ring of each pose (approach/retreat poses: the ring they
        lead into or come from).
    :param positioner_yaw: ``(N,)`` positioner yaw per pose, rad, or None (not moving).
    :param rings: the rings in scan order.
    :param scan_length: sum of the scan moves, m.
    :param rise_length: sum of the rises, m.
    :param path_length: Q = scan + rise (Eq. 14), m; approach/retreat not included.
    :param posture_count: N = sum of n_i (Eq. 15).
    :param estimated_duration: T = Q / v + N t (Eq. 18), s.
    :param speed: v, m/s.
    :param adjust_time: t, s.
    :param method: method name.
    :param casing: the casing planned for; None only in a plan decoded from a message that
        names none (empty ``CasingGeometry``).
    :param scanner: the scanner model; None only in a plan decoded from a message that gives
        none (all-zero ``ScannerModel``).
    :param transfer_length: approach, retreat and transfer motion, m (not in Q).
    :param scan_length_eq2: sum of the paper's Eq. 2 ring lengths, m.
    :param options: the options used.
    :param notes: remarks (e.g. units converted when loading a mesh).
    :param frame_id: frame of the poses ('' = the casing's frame, normally ``workpiece``).
    :param cell: identity of the cell the plan was made and verified for
        (:class:`~casescan_planner.core.cell.CellIdentity`); None for a plan not made for a
        cell (methods ``paper``, ``model``), which runs in any cell.
    :param left_out: the surfaces the plan leaves out, one line each with the section, the
        extent and the reason (:class:`~.ring_design.LeftOut`).
    """

    positions: np.ndarray
    quaternions: np.ndarray
    kinds: np.ndarray
    trigger: np.ndarray
    ring_index: np.ndarray
    positioner_yaw: Optional[np.ndarray]
    rings: List[Ring]
    scan_length: float
    rise_length: float
    path_length: float
    posture_count: int
    estimated_duration: float
    speed: float
    adjust_time: float
    method: str
    casing: Optional[Casing]
    scanner: Optional[ScannerModel]
    transfer_length: float = 0.0
    scan_length_eq2: float = 0.0
    options: Optional[PlanOptions] = None
    notes: Tuple[str, ...] = field(default_factory=tuple)
    frame_id: str = ''
    cell: Optional[CellIdentity] = None
    left_out: Tuple[str, ...] = field(default_factory=tuple)

    def __len__(self) -> int:
        """Return the number of poses."""
        return int(self.positions.shape[0])

    @property
    def rotations(self) -> np.ndarray:
        """``(N, 3, 3)`` scanner orientation matrices (columns: x, y, z axes)."""
        return tf.matrix_from_quat(self.quaternions)

    def segment_lengths(self) -> np.ndarray:
        """Length of the translation into each pose, m (``(N,)``, 0 for pose 0)."""
        d = np.linalg.norm(np.diff(self.positions, axis=0), axis=1)
        return np.concatenate([[0.0], d])

    def summary(self) -> str:
        """Human readable one-line summary."""
        return (f'{self.method}: {len(self.rings)} rings, {len(self)} poses, Q = '
                f'{self.path_length:.4f} m (scan {self.scan_length:.4f} + rise '
                f'{self.rise_length:.4f}), N = {self.posture_count}, T = '
                f'{self.estimated_duration:.2f} s')


# ---------------------------------------------------------------------- building blocks
def _cone_of(casing: Casing) -> ConeCasing:
    """Return the parametric cone of a casing (a MeshCasing's fitted cone).

    :param casing: the casing.
    :returns: the cone.
    :raises PlanningError: if it is not a casing.
    """
    cone = getattr(casing, 'cone', None)
    if not isinstance(cone, ConeCasing):
        raise PlanningError(f'casing must be a ConeCasing or MeshCasing, got '
                            f'{type(casing).__name__}')
    return cone


@dataclass(frozen=True)
class RingSpec:
    """A ring to build: wall, heights and radii before the deflection angle is chosen.

    The paper's rings (:func:`ring_specs`) give only the first four fields: they look along
    the normal of the casing's single cone. Rings of a wall profile
    (:func:`section_ring_specs`) carry their own geometry.

    :param surface: ``'outer'``, ``'inner'`` or ``'face'``.
    :param height: height of the field centre on the surface, m.
    :param radius: radius of the field centre, m.
    :param rise: Eq. 12 rise into the ring (0 for the first of a surface), m.
    :param standoff: viewing distance AW, m (0: the scanner's).
    :param view: viewing direction ``(d_r, d_z)`` in the meridian plane (None: along the
        normal of the casing's cone, the paper's rings).
    :param segment: profile segment index (-1: the casing's single cone).
    :param section: section name.
    :param gamma_max: the ring design's deflection bound, rad (NaN: not designed).
    """

    surface: str
    height: float
    radius: float
    rise: float
    standoff: float = 0.0
    view: Optional[Tuple[float, float]] = None
    segment: int = -1
    section: str = ''
    gamma_max: float = math.nan


def ring_specs(casing: Casing, scanner: ScannerModel, options: PlanOptions
               ) -> Tuple[List[RingSpec], RingLayout]:
    """Rings to scan, in scan order (outer bottom-up, then inner bottom-up).

    :param casing: casing.
    :param scanner: scanner.
    :param options: options (surfaces, compensation).
    :returns: ``(specs, layout)`` with the outer-wall layout of Eq. 3, 11, 16, 17.
    """
    cone = _cone_of(casing)
    layout = ring_layout(cone.bottom_radius, cone.height, cone.cone_angle, scanner,
                         options.compensate_overlap)
    surfaces = list(planned_surfaces(options.surfaces)[0])
    specs: List[RingSpec] = []
    for surface in surfaces:
        radii = cone.surface_radius(surface, layout.heights)
        for k in range(layout.count):
            specs.append(RingSpec(surface, float(layout.heights[k]), float(radii[k]),
                                  float(layout.rises[k])))
    return specs, layout


def design_settings(options: PlanOptions, margin: float = 0.0,
                    fixed_standoffs: Sequence[Tuple[str, float]] = ()) -> DesignSettings:
    """Return the ring-design settings of plan options (:mod:`.ring_design`).

    :param options: plan options.
    :param margin: deflection margin of the method, rad.
    :param fixed_standoffs: ``(wall, AW)`` pairs that fix a wall's standoff (AW 0: chosen).
    :returns: the settings.
    """
    walls, faces = planned_surfaces(options.surfaces)
    mode = 'fixed' if options.ring_standoff == 'fixed' else 'optimal'
    return DesignSettings(walls=walls, faces=faces, mode=mode,
                          standoff_range=tuple(options.standoff_range),
                          fixed_standoffs=tuple((w, float(a)) for w, a in fixed_standoffs
                                                if a),
                          overlap=options.ring_overlap, margin=margin, speed=options.speed,
                          adjust_time=options.adjust_time,
                          min_density=options.min_point_density,
                          min_inner_path_radius=options.min_inner_path_radius,
                          compensate=options.compensate_overlap)


def _in_bore(profile: WallProfile, point: Tuple[float, float]) -> bool:
    """Whether a scanner point lies in the bore (inner rings and faces seen from inside)."""
    return bool(in_bore(profile, point))


def order_rings(profile: WallProfile, rings: Sequence[RingDesign]) -> List[RingDesign]:
    """Scan order of designed rings: from outside bottom-up, then from the bore bottom-up.

    Inner-wall rings and face rings whose scanner point lies in the bore are scanned from
    inside, the others from outside or above the part (the paper's order: outer rings
    bottom-up, then inner rings bottom-up, section by section).

    :param profile: the wall section.
    :param rings: ring designs.
    :returns: the rings in scan order.
    """
    def key(r: RingDesign) -> Tuple[int, float, float]:
        inside = r.surface == 'inner' or (r.surface == 'face'
                                          and _in_bore(profile, r.scanner_point))
        return (1 if inside else 0, r.target[1], r.target[0])

    return sorted(rings, key=key)


def section_ring_specs(casing: Casing, scanner: ScannerModel, options: PlanOptions,
                       margin: float = 0.0,
                       fixed_standoffs: Sequence[Tuple[str, float]] = ()
                       ) -> Tuple[List[RingSpec], Tuple[LeftOut, ...]]:
    """Rings of every section of a casing's wall profile, in scan order.

    :param casing: any casing with a ``profile`` (cone, section list, mesh).
    :param scanner: scanner.
    :param options: options (surfaces, ring design).
    :param margin: deflection margin of the method, rad.
    :param fixed_standoffs: ``(wall, AW)`` pairs fixing a wall's standoff.
    :returns: ``(specs, left_out)``.
    :raises PlanningError: when the casing has no profile or nothing can be planned.
    """
    profile = _profile_of(casing)
    rings = design_rings(profile, scanner, design_settings(options, margin, fixed_standoffs),
                         Meridian(profile, clearance=options.body_clearance))
    specs = [RingSpec(r.surface, r.target[1], r.target[0], 0.0, standoff=r.standoff,
                      view=r.view, segment=r.segment, section=r.section,
                      gamma_max=r.gamma_max)
             for r in order_rings(profile, rings.rings)]
    if not specs:
        lines = '; '.join(lo.describe() for lo in rings.left_out) or 'no surface requested'
        raise PlanningError(f'nothing of the casing can be scanned with surfaces '
                            f'{options.surfaces!r}: {lines}')
    return specs, rings.left_out


def uses_sections(casing: Casing, options: PlanOptions) -> bool:
    """Whether a plan of ``casing`` is made per section (else the paper's single cone).

    The paper's layout (:func:`ring_specs`) serves a parametric cone planned with fixed
    standoffs and without faces; everything else is planned per section.

    :param casing: the casing.
    :param options: options.
    :returns: True for the ring design per section.
    """
    walls, faces = planned_surfaces(options.surfaces)
    return not (isinstance(casing, ConeCasing) and options.ring_standoff in ('fixed', 'auto')
                and not faces)


def _profile_of(casing: Casing) -> WallProfile:
    """Return the wall profile of a casing.

    :raises PlanningError: if the casing has none.
    """
    profile = getattr(casing, 'profile', None)
    if not isinstance(profile, WallProfile):
        raise PlanningError(f'casing {type(casing).__name__} has no wall profile: give a '
                            'ConeCasing, a ProfileCasing (section list) or a MeshCasing')
    return profile


def _view_frames(view: Tuple[float, float], phi: np.ndarray) -> np.ndarray:
    """Scanner orientations looking along a meridian direction at azimuths ``phi``.

    :param view: ``(d_r, d_z)``, unit.
    :param phi: ``(K,)`` azimuths of the tangent points, rad.
    :returns: ``(K, 3, 3)`` rotation matrices, columns x (travel, CCW), y = z x x, z (view).
    """
    er = np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])
    et = np.column_stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)])
    zax = view[0] * er + view[1] * np.array([0.0, 0.0, 1.0])
    yax = np.cross(zax, et)
    return np.stack([et, yax, zax], axis=2)


def _frame(surface: str, cone_angle: float, phi: np.ndarray) -> np.ndarray:
    """Scanner orientations looking along the wall normal at azimuths ``phi``.

    :param surface: ``'outer'`` or ``'inner'``.
    :param cone_angle: beta, rad.
    :param phi: ``(K,)`` azimuths of the tangent points, rad.
    :returns: ``(K, 3, 3)`` rotation matrices, columns x (travel, CCW), y = z x x, z (view).
    """
    cb, sb = math.cos(cone_angle), math.sin(cone_angle)
    er = np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])
    et = np.column_stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)])
    ez = np.array([0.0, 0.0, 1.0])
    if surface == 'outer':
        zax = -cb * er + sb * ez
    else:
        zax = cb * er - sb * ez
    yax = np.cross(zax, et)
    return np.stack([et, yax, zax], axis=2)


def build_ring(spec: RingSpec, gamma: float, cone_angle: float, scanner: ScannerModel,
               index: int, first_pose: int, gamma_max: float = 0.0
               ) -> Tuple[Ring, np.ndarray, np.ndarray, np.ndarray]:
    """Poses of one ring (see the module docstring for the sequence).

    :param spec: the ring's wall, height and radius (and its own standoff and view
        direction for a ring of a wall profile).
    :param gamma: deflection angle, rad.
    :param cone_angle: beta, rad (the paper's rings; unused with ``spec.view``).
    :param scanner: scanner (its standoff unless ``spec.standoff`` is given).
    :param index: ring index in the plan.
    :param first_pose: index of the ring's first pose in the plan.
    :param gamma_max: the field model's bound, rad (informative).
    :returns: ``(ring, positions (2n+2, 3), rotations (2n+2, 3, 3), kinds (2n+2,))``; the
        first pose's kind is RISE and is replaced by the caller for the first ring of a set.
    :raises PlanningError: on a non-positive path radius.
    """
    aw = spec.standoff or scanner.standoff
    sign = 1.0 if spec.surface == 'outer' else -1.0
    if spec.view is None:
        cb, sb = math.cos(cone_angle), math.sin(cone_angle)
        rho = spec.radius + sign * aw * cb
        z_s = spec.height - sign * aw * sb
    else:
        rho = spec.radius - aw * spec.view[0]
        z_s = spec.height - aw * spec.view[1]
    if rho <= 0.0:
        raise PlanningError(f'ring {index} ({spec.surface}): the scanner path radius '
                            f'{rho:.4f} m is not positive')
    n = ceil_count(2.0 * math.pi / gamma)
    if n < 3:
        raise PlanningError(f'ring {index}: deflection angle {math.degrees(gamma):.2f} deg '
                            'gives fewer than 3 sides; use gamma <= 120 deg')
    step = 2.0 * math.pi / n
    half = math.tan(0.5 * step) * rho
    # Eq. 19-20: the vertex poses are rot(z, k step) applied to the side-0 frame.
    phi = step * np.arange(n + 1)
    frames = _frame(spec.surface, cone_angle, phi) if spec.view is None else \
        _view_frames(spec.view, phi)                           # side k orientation
    vert_phi = step * (np.arange(1, n + 1) - 0.5)              # vertex V_k, k = 1..n
    vr = rho / math.cos(0.5 * step)
    verts = np.column_stack([vr * np.cos(vert_phi), vr * np.sin(vert_phi),
                             np.full(n, z_s)])
    start = np.array([rho, 0.0, z_s])
    count = 2 * n + 2
    pos = np.empty((count, 3))
    rot = np.empty((count, 3, 3))
    kinds = np.empty(count, dtype=np.uint8)
    pos[0], rot[0], kinds[0] = start, frames[0], RISE
    # Pose 2k+1: SCAN to V_{k+1} with side-k orientation; pose 2k+2: ADJUST to side k+1.
    pos[1:2 * n + 1:2] = verts
    rot[1:2 * n + 1:2] = frames[:n]
    kinds[1:2 * n + 1:2] = SCAN
    pos[2:2 * n + 2:2] = verts
    rot[2:2 * n + 2:2] = frames[1:n + 1]
    kinds[2:2 * n + 2:2] = ADJUST
    pos[-1], rot[-1], kinds[-1] = start, frames[0], SCAN
    side = 2.0 * half
    ring = Ring(index=index, surface=spec.surface, height=spec.height, radius=spec.radius,
                path_radius=rho, deflection_angle=float(gamma), postures=n,
                scan_length=n * side, rise_length=spec.rise, first_pose=first_pose,
                pose_count=count, scanner_height=z_s, adjust_angle=step,
                gamma_max=float(gamma_max),
                scan_length_eq2=n * (spec.radius + sign * aw) * math.tan(gamma), standoff=aw,
                segment=spec.segment, section=spec.section)
    if spec.view is not None:
        ring.scan_length_eq2 = n * rho * math.tan(gamma)
    return ring, pos, rot, kinds


def scanner_at_standoff(scanner: ScannerModel, standoff: float, what: str) -> ScannerModel:
    """Return ``scanner`` viewing from ``standoff`` (itself when unchanged).

    :param scanner: the scanner model.
    :param standoff: viewing distance AW along the wall normal, m, inside
        ``(standoff_min, standoff_max)``.
    :param what: what the standoff belongs to, for the error message.
    :returns: the model.
    :raises PlanningError: on a standoff outside the scanner's band.
    """
    aw = float(standoff)
    if not scanner.standoff_min < aw < scanner.standoff_max:
        raise PlanningError(f'{what}: standoff {aw} m outside the scanner band '
                            f'({scanner.standoff_min}, {scanner.standoff_max}) m')
    return scanner if aw == scanner.standoff else replace(scanner, standoff=aw)


def assemble_plan(casing: Casing, scanner: ScannerModel, options: PlanOptions,
                  specs: Sequence[RingSpec], gammas: Sequence[float],
                  gamma_max: Optional[Sequence[float]] = None, method: str = '',
                  standoffs: Optional[Sequence[float]] = None,
                  left_out: Sequence[str] = ()) -> ScanPlan:
    """Build the full plan from rings and their deflection angles (approach ... retreat).

    The paper's rings (specs without a view direction) get the paper's transfers; rings of
    a wall profile are joined by collision-free transits (:func:`.meridian.transit`).

    :param casing: casing.
    :param scanner: scanner.
    :param options: options.
    :param specs: rings in scan order.
    :param gammas: deflection angle per ring, rad.
    :param gamma_max: field-model bound per ring, rad (informative).
    :param method: method name recorded in the plan.
    :param standoffs: viewing distance AW per ring along the wall normal, m, each inside
        the scanner's ``(standoff_min, standoff_max)`` (default: ``scanner.standoff`` for
        every ring); the ring's path radius and height follow it, the plan keeps
        ``scanner``.
    :param left_out: lines naming what the rings leave out (:class:`~.ring_design.LeftOut`),
        recorded in the plan.
    :returns: the plan (band not yet checked).
    :raises PlanningError: on inconsistent inputs or infeasible inner rings.
    """
    if any(s.view is not None for s in specs):
        return _assemble_sections(casing, scanner, options, specs, gammas, gamma_max, method,
                                  standoffs, tuple(left_out))
    cone = _cone_of(casing)
    if len(gammas) != len(specs):
        raise PlanningError(f'{len(gammas)} deflection angles for {len(specs)} rings')
    if standoffs is not None and len(standoffs) != len(specs):
        raise PlanningError(f'{len(standoffs)} standoffs for {len(specs)} rings')
    ring_scanners = [scanner] * len(specs) if standoffs is None else \
        [scanner_at_standoff(scanner, aw, f'ring {k}') for k, aw in enumerate(standoffs)]
    beta = cone.cone_angle
    top = cone.height + options.transfer_clearance
    positions: List[np.ndarray] = []
    rotations: List[np.ndarray] = []
    kinds: List[np.ndarray] = []
    ring_of: List[np.ndarray] = []
    rings: List[Ring] = []
    count = 0

    def add(p: np.ndarray, r: np.ndarray, k: int, ring: int) -> None:
        nonlocal count
        positions.append(np.atleast_2d(p))
        rotations.append(r.reshape(-1, 3, 3))
        kinds.append(np.full(positions[-1].shape[0], k, dtype=np.uint8))
        ring_of.append(np.full(positions[-1].shape[0], ring, dtype=np.int64))
        count += positions[-1].shape[0]

    prev_surface = ''
    for idx, (spec, gamma) in enumerate(zip(specs, gammas)):
        gmax = float(gamma_max[idx]) if gamma_max is not None else 0.0
        first_of_set = spec.surface != prev_surface
        ring_scanner = ring_scanners[idx]
        if spec.surface == 'inner':
            rho = spec.radius - ring_scanner.standoff * math.cos(beta)
            if rho < options.min_inner_path_radius:
                raise PlanningError(
                    f'inner ring {idx} at z = {spec.height:.4f} m: the scanner path radius '
                    f'{rho:.4f} m (inner wall radius {spec.radius:.4f} m - standoff '
                    f'{ring_scanner.standoff} m cos(beta)) is below min_inner_path_radius '
                    f'{options.min_inner_path_radius} m: the scanner does not fit inside')
        if first_of_set:
            spec = replace(spec, rise=0.0)
        elif ring_scanner.standoff != ring_scanners[idx - 1].standoff:
            # the rise runs between the two rings' start poses, not along the generatrix
            prev = rings[-1]
            dz = spec.height - prev.height
            sign = 1.0 if spec.surface == 'outer' else -1.0
            d_aw = ring_scanner.standoff - ring_scanners[idx - 1].standoff
            spec = replace(spec, rise=float(math.hypot(
                spec.radius - prev.radius + sign * d_aw * math.cos(beta),
                dz - sign * d_aw * math.sin(beta))))
        # Lead-in of a surface set.
        ring, pos, rot, knd = build_ring(spec, gamma, beta, ring_scanner, idx, 0, gmax)
        if first_of_set:
            if prev_surface:
                # Leave the previous set: back off and go up above the top rim.
                last_p = positions[-1][-1]
                last_r = rotations[-1][-1]
                back = last_p - options.approach_distance * last_r[:, 2]
                add(back, last_r, RETREAT, idx - 1)
                add(np.array([back[0], back[1], max(top, back[2])]), last_r, RETREAT, idx - 1)
            if spec.surface == 'outer':
                behind = pos[0] - options.approach_distance * rot[0][:, 2]
                if count == 0:
                    add(behind, rot[0], APPROACH, idx)
                else:
                    add(np.array([behind[0], behind[1], max(top, behind[2])]), rot[0],
                        APPROACH, idx)
                    add(behind, rot[0], APPROACH, idx)
            else:
                add(np.array([pos[0][0], pos[0][1], max(top, pos[0][2])]), rot[0], APPROACH,
                    idx)
            knd = knd.copy()
            knd[0] = APPROACH
        ring.first_pose = count
        add(pos, rot, 0, idx)
        kinds[-1] = knd
        rings.append(ring)
        prev_surface = spec.surface
    # Final retreat.
    last_p, last_r = positions[-1][-1], rotations[-1][-1]
    if prev_surface == 'outer':
        back = last_p - options.approach_distance * last_r[:, 2]
        add(back, last_r, RETREAT, len(rings) - 1)
        add(np.array([back[0], back[1], max(top, back[2])]), last_r, RETREAT, len(rings) - 1)
    else:
        add(np.array([last_p[0], last_p[1], max(top, last_p[2])]), last_r, RETREAT,
            len(rings) - 1)
    return _finish(casing, scanner, options, positions, rotations, kinds, ring_of, rings,
                   method)


def _finish(casing: Casing, scanner: ScannerModel, options: PlanOptions,
            positions: List[np.ndarray], rotations: List[np.ndarray], kinds: List[np.ndarray],
            ring_of: List[np.ndarray], rings: List[Ring], method: str,
            left_out: Tuple[str, ...] = ()) -> ScanPlan:
    """Stack the pose blocks of a plan and compute its totals (Eq. 14, 15, 18).

    :returns: the plan.
    """
    P = np.vstack(positions)
    R = np.concatenate(rotations, axis=0)
    K = np.concatenate(kinds)
    ring_index = np.concatenate(ring_of)
    Q_scan = float(sum(r.scan_length for r in rings))
    Q_rise = float(sum(r.rise_length for r in rings))
    seg = np.concatenate([[0.0], np.linalg.norm(np.diff(P, axis=0), axis=1)])
    transfer = float(seg[(K == APPROACH) | (K == RETREAT)].sum())
    n_total = int(sum(r.postures for r in rings))
    Q = Q_scan + Q_rise
    duration = Q / options.speed + n_total * options.adjust_time
    notes = tuple(getattr(casing, 'notes', ())) + tuple(left_out)
    return ScanPlan(positions=P, quaternions=tf.quat_from_matrix(R), kinds=K,
                    trigger=K == SCAN, ring_index=ring_index, positioner_yaw=None,
                    rings=rings, scan_length=Q_scan, rise_length=Q_rise, path_length=Q,
                    posture_count=n_total, estimated_duration=duration, speed=options.speed,
                    adjust_time=options.adjust_time, method=method or options.method,
                    casing=casing, scanner=scanner, transfer_length=transfer,
                    scan_length_eq2=float(sum(r.scan_length_eq2 for r in rings)),
                    options=options, notes=notes, left_out=tuple(left_out))


def _assemble_sections(casing: Casing, scanner: ScannerModel, options: PlanOptions,
                       specs: Sequence[RingSpec], gammas: Sequence[float],
                       gamma_max: Optional[Sequence[float]], method: str,
                       standoffs: Optional[Sequence[float]], left_out: Tuple[str, ...]
                       ) -> ScanPlan:
    """:func:`assemble_plan` for rings of a wall profile (transits in the meridian plane).

    A ring scanned from outside is approached from ``approach_distance`` behind its start
    pose along the view and left the same way; a ring in the bore from above it (the
    transits of :func:`.meridian.transit` go over the top rim, ``transfer_clearance`` above
    the part). The plan starts behind (or above) its first ring and ends backed off and up
    above the part.

    :raises PlanningError: on inconsistent inputs or when two rings have no clear transit.
    """
    if len(gammas) != len(specs):
        raise PlanningError(f'{len(gammas)} deflection angles for {len(specs)} rings')
    if standoffs is not None and len(standoffs) != len(specs):
        raise PlanningError(f'{len(standoffs)} standoffs for {len(specs)} rings')
    profile = _profile_of(casing)
    meridian = Meridian(profile, clearance=options.body_clearance)
    top = profile.z_max + options.transfer_clearance
    outside = profile.r_max + options.transfer_clearance + max(meridian.body.size)
    positions: List[np.ndarray] = []
    rotations: List[np.ndarray] = []
    kinds: List[np.ndarray] = []
    ring_of: List[np.ndarray] = []
    rings: List[Ring] = []
    count = 0

    def add(p: np.ndarray, r: np.ndarray, k: int, ring: int) -> None:
        nonlocal count
        positions.append(np.atleast_2d(p))
        rotations.append(r.reshape(-1, 3, 3))
        kinds.append(np.full(positions[-1].shape[0], k, dtype=np.uint8))
        ring_of.append(np.full(positions[-1].shape[0], ring, dtype=np.int64))
        count += positions[-1].shape[0]

    def back_of(p: np.ndarray, rot: np.ndarray, bore: bool) -> np.ndarray:
        return p.copy() if bore else p - options.approach_distance * rot[:, 2]

    prev: Optional[Tuple[np.ndarray, np.ndarray, bool]] = None
    for idx, (spec, gamma) in enumerate(zip(specs, gammas)):
        if standoffs is not None:
            spec = replace(spec, standoff=float(scanner_at_standoff(
                scanner, standoffs[idx], f'ring {idx}').standoff))
        gmax = float(gamma_max[idx]) if gamma_max is not None else 0.0
        ring, pos, rot, knd = build_ring(spec, gamma, 0.0, scanner, idx, 0, gmax)
        bore = _in_bore(profile, (ring.path_radius, ring.scanner_height))
        if bore and ring.path_radius < options.min_inner_path_radius:
            raise PlanningError(
                f'ring {idx} ({spec.section}, {spec.surface}): the scanner path radius '
                f'{ring.path_radius:.4f} m is below min_inner_path_radius '
                f'{options.min_inner_path_radius} m: the scanner does not fit inside')
        knd = knd.copy()
        q_start = tf.quat_from_matrix(rot[0])
        b_start = back_of(pos[0], rot[0], bore)
        if prev is None:
            first = np.array([b_start[0], b_start[1], max(top, b_start[2])]) if bore \
                else b_start
            add(first, rot[0], APPROACH, idx)
            knd[0] = APPROACH
            ring.rise_length = 0.0
        else:
            pa, ra, bore_a = prev
            qa = tf.quat_from_matrix(ra)
            way = transit(meridian, pa, qa, back_of(pa, ra, bore_a), pos[0], q_start,
                          b_start, top, outside)
            if way is None:
                raise PlanningError(
                    f'no collision-free transit from ring {idx - 1} ({rings[-1].section}, '
                    f'{rings[-1].surface}) to ring {idx} ({spec.section}, {spec.surface}) '
                    f'with the scanner body {options.body_clearance} m clear of the part')
            if way:
                for w in way:
                    kind = RETREAT if w.kind == 'retreat' else APPROACH
                    add(w.position, tf.matrix_from_quat(w.quat), kind,
                        idx - 1 if kind == RETREAT else idx)
                knd[0] = APPROACH
                ring.rise_length = 0.0
            else:
                ring.rise_length = float(np.linalg.norm(pos[0] - pa))
        ring.first_pose = count
        add(pos, rot, 0, idx)
        kinds[-1] = knd
        rings.append(ring)
        prev = (pos[-1], rot[-1], bore)
    assert prev is not None
    pa, ra, bore_a = prev
    back = back_of(pa, ra, bore_a)
    if not bore_a:
        add(back, ra, RETREAT, len(rings) - 1)
    add(np.array([back[0], back[1], max(top, back[2])]), ra, RETREAT, len(rings) - 1)
    return _finish(casing, scanner, options, positions, rotations, kinds, ring_of, rings,
                   method, left_out)


def paper_cone_check(casing: Casing, options: PlanOptions) -> None:
    """Refuse what method ``'paper'`` does not plan: anything but one cone's two walls.

    The paper's method (Eq. 2-18 with the printed deflection angles) is made for a single
    truncated cone widening upward; a mesh or section list qualifies when its profile is
    one such cone (one outer and one inner wall segment).

    :param casing: the casing.
    :param options: options (``surfaces``).
    :raises PlanningError: naming why and which methods plan the part.
    """
    walls, faces = planned_surfaces(options.surfaces)
    use = "use method 'model' or 'optimized'"
    if faces:
        raise PlanningError(f"method 'paper' plans the walls of the paper's cone, not faces "
                            f"(plan.surfaces {options.surfaces!r}); {use}")
    if isinstance(casing, ConeCasing):
        return
    profile = getattr(casing, 'profile', None)
    if isinstance(profile, WallProfile):
        outer, inner = profile.segments_of('outer'), profile.segments_of('inner')
        if len(outer) != 1 or len(inner) != 1 or outer[0].kind != 'cone' \
                or outer[0].beta <= 0.0:
            names = ', '.join(s.name for s in profile.sections)
            raise PlanningError(
                f"method 'paper' plans the paper's single cone widening upward; this casing "
                f'has {len(profile.sections)} sections ({names}) with {len(outer)} outer and '
                f'{len(inner)} inner wall segments; {use} (rings per section)')
    try:
        _cone_of(casing)
    except PlannerError as exc:
        raise PlanningError(f"method 'paper' needs the casing's single cone: {exc}; {use}"
                            ) from exc


def check_posture_limit(plan: ScanPlan, limit: int) -> None:
    """Refuse a plan with more posture adjustments than ``limit`` (0: no limit).

    :param plan: the plan.
    :param limit: ``plan.max_postures``.
    :raises PlanningError: naming the sections by their postures, most first.
    """
    if not limit or plan.posture_count <= limit:
        return
    per: Dict[str, List[int]] = {}
    for r in plan.rings:
        name = r.section or f'{r.surface} wall'
        per.setdefault(name, []).append(r.postures)
    worst = sorted(per.items(), key=lambda kv: -sum(kv[1]))
    parts = ', '.join(f'{name}: {sum(n)} in {len(n)} ring(s)' for name, n in worst)
    raise PlanningError(
        f'the plan needs {plan.posture_count} posture adjustments, more than plan.max_postures '
        f'{limit}: {parts}; section {worst[0][0]!r} needs the most (raise the limit, widen '
        'plan.standoff_range or plan fewer surfaces)')


def plan_scan(casing: Casing, scanner: ScannerModel, options: Optional[PlanOptions] = None,
              method_options: Any = None, cell_check: Optional['CellCheck'] = None,
              cell: Any = None) -> ScanPlan:
    """Plan the scan of a casing with a registered method (:mod:`.methods`).

    :param casing: :class:`ConeCasing` or :class:`MeshCasing` (its fitted cone is used).
    :param scanner: scanner model.
    :param options: options; default :class:`PlanOptions` (Table 4 of the paper).
    :param method_options: options of ``options.method``: None (its defaults), its options
        instance, or ``{option name: value}`` (see :func:`.methods.method_options`).
    :param cell_check: the cell to plan for, for methods that need one; None: the
        registered cell-check factory's check of ``cell`` (built for ``casing`` and closed
        again here).
    :param cell: the cell description (:class:`~casescan_planner.core.cell.CellLayout`)
        the factory builds the check for when ``cell_check`` is None; None: its default
        cell.
    :returns: the plan, band-checked in 3D when ``options.check_band``. A plan of a method
        that needs a cell names that cell (:attr:`ScanPlan.cell` = the check's
        ``identity``); the others name none (they run in any cell).
    :raises PlannerError: (a subclass) with a message that says what is wrong.
    """
    from casescan_planner.core.check import check_band

    options = options or PlanOptions()
    if not isinstance(options, PlanOptions):
        raise PlanningError(f'options must be PlanOptions, got {type(options).__name__}')
    if not isinstance(scanner, ScannerModel):
        raise PlanningError(f'scanner must be a ScannerModel, got {type(scanner).__name__}')
    _profile_of(casing)
    options.validate()
    method = get_method(options.method)
    mopts = method_options_of(method, method_options)
    own = None
    if method.needs_cell and cell_check is None:
        own = cell_check = make_cell_check(casing, cell)
    try:
        plan = method.plan(casing, scanner, options, mopts,
                           cell_check if method.needs_cell else None)
        plan = replace(plan, cell=cell_check.identity if method.needs_cell else None)
    finally:
        if own is not None:
            own.close()
    if plan.method != method.name:
        raise PlanningError(f'method {method.name!r} returned a plan of method '
                            f'{plan.method!r}')
    check_posture_limit(plan, options.max_postures)
    if options.check_band:
        report = check_band(plan)
        if not report.ok:
            raise PlanningError(report.message)
    return plan
