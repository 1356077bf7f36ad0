"""Planning methods as plug-ins: the :class:`PlanMethod` interface and its registry (ROS-free).

A planning method is a class registered under the entry-point group :data:`METHOD_GROUP`
(``casescan_planner.methods``) in its package's ``setup.py``::

    entry_points={'casescan_planner.methods': ['paper = casescan_planner.core.'
                                               'ring_methods:PaperMethod']}

The entry point's name is the method's name (``PlanOptions.method``, ``plan.method``,
``ScanPlan.method``). The registry loads the class on first use, makes one instance and
checks it against :class:`PlanMethod`; the planner never names a method's module. A
method's options are a :class:`~casescan_planner.core.method_options.MethodOptions`
dataclass (:attr:`PlanMethod.options_type`), which the planner node turns into
``<method>.<option>`` parameters and ``plan_scan`` requests fill by name.

Methods that plan for a robot cell get a :class:`~casescan_planner.core.cell_check.
CellCheck` from a factory registered under :data:`CELL_CHECK_GROUP`
(``casescan_planner.cell_checks``; the simulator provides one):
``factory(casing, cell=None) -> CellCheck``, where ``cell`` is a cell description object
of the provider (None = its default cell).

Every registered method is held to the same contract (``test/test_method_contract.py``):
scan moves inside the laser band, poses facing the wall, totals that follow from the
poses (Eq. 14, 15, 18), and, for :attr:`PlanMethod.cell_verified` methods, a plan the cell
check verifies.
"""
from __future__ import annotations

import importlib.metadata
import threading
from typing import (TYPE_CHECKING, Any, Callable, ClassVar, Dict, List, Optional, Protocol,
                    Tuple, Type, runtime_checkable)

from casescan_common.core.params import ParamSpec
from casescan_planner.core.method_options import MethodOptions
from casescan_planner.errors import PlanningError

if TYPE_CHECKING:  # pragma: no cover
    from casescan_planner.core.cell_check import CellCheck
    from casescan_planner.core.plan import PlanOptions, ScanPlan
    from casescan_planner.core.scanner import ScannerModel

#: Entry-point group of the planning methods (name = method name, value = the class).
METHOD_GROUP = 'casescan_planner.methods'
#: Entry-point group of the cell-check factories (``factory(casing, cell=None)``).
CELL_CHECK_GROUP = 'casescan_planner.cell_checks'


@runtime_checkable
class PlanMethod(Protocol):
    """A planning method (see the module docstring).

    A class with a no-argument constructor and these attributes. ``plan`` may use the
    building blocks of :mod:`casescan_planner.core.plan` (``ring_specs``, ``build_ring``,
    ``assemble_plan``); it must return a plan whose ``method`` is :attr:`name`.
    """

    #: method name, equal to the entry point's name
    name: ClassVar[str]
    #: one line for parameter descriptions and docs
    summary: ClassVar[str]
    #: the options dataclass (``MethodOptions`` itself for a method without options)
    options_type: ClassVar[Type[MethodOptions]]
    #: ``plan`` needs a cell check (the planner builds one when none is given)
    needs_cell: ClassVar[bool]
    #: every plan is verified for the cell check it was given (``verify_plan`` ok)
    cell_verified: ClassVar[bool]

    def plan(self, casing: Any, scanner: 'ScannerModel', plan_options: 'PlanOptions',
             method_options: MethodOptions, cell: Optional['CellCheck']) -> 'ScanPlan':
        """Plan the scan of ``casing``.

        :param casing: ``ConeCasing`` or ``MeshCasing``.
        :param scanner: scanner model.
        :param plan_options: the options every method shares (validated).
        :param method_options: an instance of :attr:`options_type` (validated).
        :param cell: the cell check, None for a method that does not need one.
        :returns: the plan (``plan_scan`` then checks the laser band).
        :raises PlannerError: (a subclass) naming what is wrong.
        """


_lock = threading.Lock()
_groups: Dict[str, Dict[str, importlib.metadata.EntryPoint]] = {}
_methods: Dict[str, PlanMethod] = {}


def entry_points(group: str) -> Dict[str, importlib.metadata.EntryPoint]:
    """Return the installed entry points of a group by name (read once per process).

    :param group: entry-point group.
    :returns: ``{name: entry point}``.
    """
    with _lock:
        if group not in _groups:
            _groups[group] = {ep.name: ep
                              for ep in importlib.metadata.entry_points(group=group)}
        return dict(_groups[group])


def method_names() -> Tuple[str, ...]:
    """Names of every registered planning method, sorted."""
    return tuple(sorted(entry_points(METHOD_GROUP)))


def get_method(name: str) -> PlanMethod:
    """Return the registered method ``name`` (loaded and checked on first use).

    :param name: method name.
    :returns: the method instance.
    :raises PlanningError: on an unknown name (the message lists every registered method),
        a method whose package cannot be imported, or a class that breaks the interface.
    """
    with _lock:
        if name in _methods:
            return _methods[name]
    points = entry_points(METHOD_GROUP)
    if name not in points:
        raise PlanningError(f'plan.method must be one of {sorted(points)} (entry points '
                            f'{METHOD_GROUP!r}), got {name!r}')
    ep = points[name]
    try:
        cls = ep.load()
    except Exception as exc:  # an installed plug-in that does not import
        raise PlanningError(f'planning method {name!r} ({ep.value}) cannot be loaded: '
                            f'{type(exc).__name__}: {exc}') from exc
    method = _checked(name, ep.value, cls)
    with _lock:
        return _methods.setdefault(name, method)


def _checked(name: str, where: str, cls: Any) -> PlanMethod:
    """Instantiate a method class and check it against :class:`PlanMethod`.

    :raises PlanningError: naming what the class lacks.
    """
    if not isinstance(cls, type):
        raise PlanningError(f'entry point {name!r} ({where}) must name a class, got '
                            f'{type(cls).__name__}')
    method = cls()
    if not isinstance(method, PlanMethod):
        missing = [a for a in ('name', 'summary', 'options_type', 'needs_cell',
                               'cell_verified', 'plan') if not hasattr(method, a)]
        raise PlanningError(f'planning method class {cls.__name__} ({where}) lacks {missing}')
    if method.name != name:
        raise PlanningError(f'planning method class {cls.__name__} ({where}) is named '
                            f'{method.name!r} but registered as {name!r}')
    if not (isinstance(method.options_type, type)
            and issubclass(method.options_type, MethodOptions)):
        raise PlanningError(f'{cls.__name__}.options_type must be a MethodOptions dataclass')
    method.options_type.specs()          # raises on a badly declared option
    return method


def all_methods() -> Dict[str, PlanMethod]:
    """Every registered method, loaded: ``{name: method}``.

    :raises PlanningError: when one cannot be loaded.
    """
    return {name: get_method(name) for name in method_names()}


def method_options(method: PlanMethod, values: Any = None) -> MethodOptions:
    """Return the options of ``method`` from ``values``.

    :param method: the method.
    :param values: None (defaults), an instance of ``method.options_type``, or a mapping
        ``{option name: value}`` (names with or without ``'<method>.'``; the others keep
        their defaults).
    :returns: a validated instance of ``method.options_type``.
    :raises PlanningError: on an unknown option name or a bad value.
    """
    cls = method.options_type
    if values is None:
        return cls()
    if isinstance(values, cls):
        return values
    if isinstance(values, MethodOptions):
        raise PlanningError(f'method {method.name!r} takes {cls.__name__}, got '
                            f'{type(values).__name__}')
    try:
        items = dict(values)
    except (TypeError, ValueError):
        raise PlanningError(f'method options must be a mapping of option names to values, '
                            f'got {type(values).__name__}') from None
    return cls.from_values(items, prefix=method.name + '.')


def method_parameter_specs() -> List[ParamSpec]:
    """Node parameters ``<method>.<option>`` of every registered method, method by method.

    What the planner node declares beside its own table (and its reference page lists).

    :raises PlanningError: when a registered method cannot be loaded.
    """
    return [spec.param_spec(f'{name}.{spec.name}') for name, method in all_methods().items()
            for spec in method.options_type.specs()]


CellCheckFactory = Callable[..., 'CellCheck']


def cell_check_providers() -> Tuple[str, ...]:
    """Names of the registered cell-check factories, sorted."""
    return tuple(sorted(entry_points(CELL_CHECK_GROUP)))


def make_cell_check(casing: Any, cell: Any = None, provider: Optional[str] = None
                    ) -> 'CellCheck':
    """Build a cell check for a casing through the registered factory.

    :param casing: the casing the cell holds.
    :param cell: the provider's cell description object (None = its default cell).
    :param provider: factory name (default: the only one registered).
    :returns: the cell check (the caller closes it).
    :raises PlanningError: when no factory (or, without ``provider``, more than one) is
        registered, or the factory fails.
    """
    points = entry_points(CELL_CHECK_GROUP)
    if provider is None:
        if len(points) != 1:
            raise PlanningError(
                f'a cell check is needed and {len(points)} are registered under '
                f'{CELL_CHECK_GROUP!r} ({sorted(points)}); install casescan_scanner_sim '
                'or name the provider')
        provider = next(iter(points))
    if provider not in points:
        raise PlanningError(f'cell check provider must be one of {sorted(points)}, got '
                            f'{provider!r}')
    try:
        factory = points[provider].load()
    except Exception as exc:
        raise PlanningError(f'cell check {provider!r} ({points[provider].value}) cannot be '
                            f'loaded: {type(exc).__name__}: {exc}') from exc
    try:
        return factory(casing, cell)
    except PlanningError:
        raise
    except Exception as exc:  # the provider's own error classes
        raise PlanningError(f'cell check {provider!r} cannot be built for this casing and '
                            f'cell: {type(exc).__name__}: {exc}') from exc
