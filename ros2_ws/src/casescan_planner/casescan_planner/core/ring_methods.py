"""The paper's planning methods ``'paper'`` and ``'model'`` (ROS-free).

Both build the paper's rings (Eq. 3, 11, 16, 17; :func:`~.plan.ring_specs`) and differ in
the deflection angle gamma of each ring:

* ``'paper'`` (:class:`PaperMethod`): the angles given in ``PlanOptions.deflection_angles``
  (the printed Table 3 / 4 choices by default);
* ``'model'`` (:class:`ModelMethod`): the field model's largest angle (Eq. 10 on the outer
  wall, the whole-fan band check inside) minus ``PlanOptions.deflection_margin``.

Their options are fields of :class:`~.plan.PlanOptions` (``plan.deflection_angles``,
``plan.deflection_margin``: the ``PlanScan`` request has carried them from the start), so
their own options types are empty. Neither uses a cell. Registered in ``setup.py`` under
``casescan_planner.methods`` (see :mod:`.methods`).
"""
from __future__ import annotations

import abc
import math
from typing import Any, ClassVar, List, Optional, Sequence, Tuple, Type

from casescan_planner.core.field import max_deflection
from casescan_planner.core.method_options import MethodOptions
from casescan_planner.core.plan import (PlanOptions, RingSpec, ScanPlan, assemble_plan,
                                        paper_cone_check, ring_specs, section_ring_specs,
                                        uses_sections)
from casescan_planner.core.scanner import ScannerModel
from casescan_planner.errors import PlannerError, PlanningError


def gamma_bounds(specs: Sequence[RingSpec], scanner: ScannerModel) -> List[float]:
    """Field-model gamma_max of every ring (Eq. 10 outer, whole-fan check inner).

    :param specs: rings.
    :param scanner: scanner.
    :returns: gamma_max per ring, rad.
    """
    return [max_deflection(s.radius, scanner, s.surface) for s in specs]


class _PaperRings(abc.ABC):
    """The paper's rings with one deflection angle per ring chosen by the subclass."""

    options_type: ClassVar[Type[MethodOptions]] = MethodOptions
    needs_cell: ClassVar[bool] = False
    cell_verified: ClassVar[bool] = False
    name: ClassVar[str] = ''

    def plan(self, casing: Any, scanner: ScannerModel, plan_options: PlanOptions,
             method_options: MethodOptions, cell: Optional[Any]) -> ScanPlan:
        """Plan the rings with :meth:`gammas` (see :class:`~.methods.PlanMethod`)."""
        specs, layout = ring_specs(casing, scanner, plan_options)
        gammas, bounds = self.gammas(specs, layout.count, scanner, plan_options)
        return assemble_plan(casing, scanner, plan_options, specs, gammas, bounds, self.name)

    @abc.abstractmethod
    def gammas(self, specs: List[RingSpec], per_surface: int, scanner: ScannerModel,
               plan_options: PlanOptions) -> Tuple[List[float], List[float]]:
        """Deflection angle and field-model bound of every ring, rad (the subclass's rule).

        :param specs: rings in scan order.
        :param per_surface: rings per surface.
        :param scanner: scanner.
        :param plan_options: options.
        :returns: ``(gammas, gamma_max)``.
        """


class PaperMethod(_PaperRings):
    """Method ``'paper'``: the deflection angles are given per ring.

    It plans the paper's part only: one truncated cone widening upward, its two walls
    (:func:`~.plan.paper_cone_check` refuses anything else, naming ``model`` and
    ``optimized``, which plan rings per section).
    """

    name: ClassVar[str] = 'paper'
    summary: ClassVar[str] = ("the paper's rings with the deflection angle of each ring "
                              'given in plan.deflection_angles (Table 4 by default)')

    def plan(self, casing: Any, scanner: ScannerModel, plan_options: PlanOptions,
             method_options: MethodOptions, cell: Optional[Any]) -> ScanPlan:
        """Refuse what is not the paper's cone, then plan its rings."""
        paper_cone_check(casing, plan_options)
        return super().plan(casing, scanner, plan_options, method_options, cell)

    def gammas(self, specs: List[RingSpec], per_surface: int, scanner: ScannerModel,
               plan_options: PlanOptions) -> Tuple[List[float], List[float]]:
        """Return the given angles (see :meth:`_PaperRings.gammas`).

        :raises PlanningError: if the number of angles does not match the rings.
        """
        given = list(plan_options.deflection_angles)
        if len(given) == len(specs):
            gammas = given
        elif len(given) == 1:
            gammas = given * len(specs)
        elif len(given) == per_surface:
            gammas = given * (len(specs) // per_surface)
        else:
            raise PlanningError(
                f"method 'paper' needs one deflection angle per ring: this casing has "
                f'{per_surface} rings per surface ({len(specs)} planned), got {len(given)} '
                'angles in plan.deflection_angles')
        bounds = [math.nan] * len(specs)
        try:
            bounds = gamma_bounds(specs, scanner)
        except PlannerError:
            pass  # informative only for 'paper'; the 3D band check decides feasibility
        return gammas, bounds


class ModelMethod(_PaperRings):
    """Method ``'model'``: gamma of each ring = gamma_max - margin (Eq. 10).

    On a casing planned per section (:func:`~.plan.uses_sections`: a multi-section
    profile, faces, or ``plan.ring_standoff`` ``'optimal'``) the rings come from the ring
    design of every wall segment and face (:func:`~.plan.section_ring_specs`: standoff
    and pitch per ring minimising Eq. 18); surfaces the scanner cannot reach are left out
    by name and listed in the plan.
    """

    name: ClassVar[str] = 'model'
    summary: ClassVar[str] = ("the paper's rings with the field model's largest deflection "
                              'angle (Eq. 10) minus plan.deflection_margin')

    def plan(self, casing: Any, scanner: ScannerModel, plan_options: PlanOptions,
             method_options: MethodOptions, cell: Optional[Any]) -> ScanPlan:
        """Plan per section when the casing needs it, else the paper's rings."""
        if not uses_sections(casing, plan_options):
            return super().plan(casing, scanner, plan_options, method_options, cell)
        margin = plan_options.deflection_margin
        specs, left = section_ring_specs(casing, scanner, plan_options, margin=margin)
        bounds = [s.gamma_max for s in specs]
        gammas = [g - margin for g in bounds]
        return assemble_plan(casing, scanner, plan_options, specs, gammas, bounds, self.name,
                             left_out=[lo.describe() for lo in left])

    def gammas(self, specs: List[RingSpec], per_surface: int, scanner: ScannerModel,
               plan_options: PlanOptions) -> Tuple[List[float], List[float]]:
        """Return the largest angles minus the margin (see :meth:`_PaperRings.gammas`).

        :raises PlanningError: if the margin leaves no positive deflection.
        """
        bounds = gamma_bounds(specs, scanner)
        gammas = []
        for k, g in enumerate(bounds):
            value = g - plan_options.deflection_margin
            if value < math.radians(0.5):
                raise PlanningError(
                    f'ring {k}: gamma_max {math.degrees(g):.3f} deg minus the margin '
                    f'{math.degrees(plan_options.deflection_margin):.3f} deg leaves less '
                    'than 0.5 deg')
            gammas.append(value)
        return gammas, bounds
