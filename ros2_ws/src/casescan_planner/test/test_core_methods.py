"""Tests of the plug-in interface: method registry, method options, cell-check factory.

The registry's oracle is the installed package metadata read directly with
``importlib.metadata``; plug-ins that break the interface are made here and put into the
registry in place of the installed entry points.
"""
import importlib.metadata
import math
from dataclasses import dataclass
from typing import ClassVar, Tuple

import pytest

from casescan_planner.core import methods
from casescan_planner.core.casing import paper_casing
from casescan_planner.core.cell import CellIdentity
from casescan_planner.core.method_options import MethodOptions, OptionSpec, option, \
    options_table
from casescan_planner.core.plan import PlanOptions, assemble_plan, plan_scan, ring_specs
from casescan_planner.core.ring_methods import ModelMethod, PaperMethod
from casescan_planner.core.scanner import paper_scanner
from casescan_planner.errors import PlanningError

SC = paper_scanner()


@dataclass(frozen=True)
class SidesOptions(MethodOptions):
    sides: int = option(60, range=(3, 720), description='Polygon sides of every ring')
    margin: float = option(0.0, unit='rad', range=(0.0, 0.1), description='Unused margin')
    modes: Tuple[str, ...] = option(('a',), choices=('a', 'b'), min_items=1,
                                    description='Modes')

    def check(self):
        if self.sides % 2 and self.margin > 0.05:
            raise PlanningError('odd sides need margin <= 0.05')


class SidesMethod:
    """A method made here: every ring with the same number of sides."""

    name: ClassVar[str] = 'sides'
    summary: ClassVar[str] = 'every ring with n sides'
    options_type: ClassVar[type] = SidesOptions
    needs_cell: ClassVar[bool] = False
    cell_verified: ClassVar[bool] = False
    calls: ClassVar[list] = []

    def plan(self, casing, scanner, plan_options, method_options, cell):
        self.calls.append((method_options, cell))
        specs, _ = ring_specs(casing, scanner, plan_options)
        gammas = [2 * math.pi / method_options.sides] * len(specs)
        return assemble_plan(casing, scanner, plan_options, specs, gammas, method=self.name)


class _EntryPoint:
    """Stands for an installed entry point whose ``load`` returns ``obj``."""

    def __init__(self, name, obj):
        self.name, self.value, self._obj = name, f'test:{name}', obj

    def load(self):
        return self._obj


@pytest.fixture
def registry(monkeypatch):
    """The registry with extra entry points: ``registry(group, name, obj)``."""
    groups = {g: methods.entry_points(g)
              for g in (methods.METHOD_GROUP, methods.CELL_CHECK_GROUP)}
    monkeypatch.setattr(methods, '_groups', groups)
    monkeypatch.setattr(methods, '_methods', {})

    def add(group, name, obj):
        groups[group][name] = _EntryPoint(name, obj)
    return add


def test_registry_is_the_installed_metadata():
    installed = {ep.name: ep.value for ep in
                 importlib.metadata.entry_points(group='casescan_planner.methods')}
    assert methods.method_names() == tuple(sorted(installed))
    assert installed['paper'] == 'casescan_planner.core.ring_methods:PaperMethod'
    assert isinstance(methods.get_method('paper'), PaperMethod)
    assert isinstance(methods.get_method('model'), ModelMethod)
    assert methods.get_method('paper') is methods.get_method('paper')   # one instance


def test_unknown_method_lists_every_registered_one():
    with pytest.raises(PlanningError) as err:
        plan_scan(paper_casing(False), SC, PlanOptions(method='bogus'))
    for name in methods.method_names():          # 'optimized' too when installed
        assert repr(name) in str(err.value)


def test_a_plugin_plans_with_its_options(registry):
    registry(methods.METHOD_GROUP, 'sides', SidesMethod)
    assert 'sides' in methods.method_names()
    SidesMethod.calls.clear()
    plan = plan_scan(paper_casing(False), SC, PlanOptions(method='sides'),
                     method_options={'sides.sides': 40, 'margin': 0.01})
    assert plan.method == 'sides' and [r.postures for r in plan.rings] == [40, 40, 40]
    opts, cell = SidesMethod.calls[-1]
    assert opts == SidesOptions(sides=40, margin=0.01) and cell is None
    for bad, text in (({'sides': 2}, r'sides.sides must be in \[3, 720\], got 2'),
                      ({'sides': 4.5}, 'sides.sides must be an integer'),
                      ({'margin': True}, 'sides.margin must be a number'),
                      ({'modes': ['c']}, r"sides.modes\[0\] must be one of \['a', 'b'\]"),
                      ({'modes': []}, 'sides.modes needs at least 1 item'),
                      ({'width': 1.0}, r"unknown option 'width'; the options of method "
                                       r"'sides' are \['sides.sides', 'sides.margin', "
                                       r"'sides.modes'\]"),
                      ({'sides': 41, 'margin': 0.08}, 'odd sides need margin')):
        with pytest.raises(PlanningError, match=text):
            plan_scan(paper_casing(False), SC, PlanOptions(method='sides'), method_options=bad)
    with pytest.raises(PlanningError, match="method 'paper' has no options"):
        plan_scan(paper_casing(False), SC, PlanOptions(method='paper'),
                  method_options={'sides': 40})


def test_option_declarations():
    specs = {s.name: s for s in SidesOptions.specs()}
    assert specs['sides'] == OptionSpec('sides', 'int', 60, '', (3.0, 720.0), None, 0,
                                        'Polygon sides of every ring')
    assert specs['modes'].type == 'str[]' and specs['modes'].default == ('a',)
    p = specs['margin'].param_spec('sides.margin')
    assert (p.name, p.type, p.default, p.range) == ('sides.margin', 'double', 0.0, (0.0, 0.1))
    assert p.description.endswith(', rad')
    assert specs['modes'].param_spec('sides.modes').constraints.startswith('each one of: a, b')
    table = options_table(SidesOptions, 'sides.')
    assert '| `sides.sides` | int | `60` |  | [3, 720] | Polygon sides of every ring |' in table
    assert options_table(MethodOptions) == ''

    @dataclass(frozen=True)
    class Undeclared(MethodOptions):
        x: float = 1.0
    with pytest.raises(PlanningError, match='declared with option'):
        Undeclared.specs()


def test_broken_plugins_are_refused_with_the_reason(registry):
    class NoPlan:
        name = 'noplan'
        summary = ''
        options_type = MethodOptions
        needs_cell = cell_verified = False

    class Misnamed(SidesMethod):
        name = 'other'

    class BadOptions(SidesMethod):
        name = 'badopts'
        options_type = dict

    class WrongMethod(SidesMethod):
        name = 'wrong'

        def plan(self, *args):
            return replace_method(super().plan(*args))

    def replace_method(plan):
        from dataclasses import replace
        return replace(plan, method='paper')

    for name, obj, text in (('noplan', NoPlan, r"lacks \['plan'\]"),
                            ('misnamed', Misnamed, "named 'other' but registered as"),
                            ('badopts', BadOptions, 'options_type must be a MethodOptions'),
                            ('func', len, 'must name a class')):
        registry(methods.METHOD_GROUP, name, obj)
        with pytest.raises(PlanningError, match=text):
            methods.get_method(name)
    registry(methods.METHOD_GROUP, 'wrong', WrongMethod)
    with pytest.raises(PlanningError, match="returned a plan of method 'paper'"):
        plan_scan(paper_casing(False), SC, PlanOptions(method='wrong'))


def test_cell_check_comes_from_the_factory(registry):
    made = []

    class Cell:
        name, min_targets = 'test cell', 4
        identity = CellIdentity('test cell', 'ab' * 32)

        def close(self):
            made.append('closed')

    def factory(casing, cell=None):
        made.append(('made', cell))
        return Cell()

    class NeedsCell(SidesMethod):
        name = 'needscell'
        needs_cell = True

    methods._groups[methods.CELL_CHECK_GROUP].clear()     # the fixture's copy: none
    registry(methods.METHOD_GROUP, 'needscell', NeedsCell)
    with pytest.raises(PlanningError, match='a cell check is needed and 0 are registered'):
        plan_scan(paper_casing(False), SC, PlanOptions(method='needscell'))
    registry(methods.CELL_CHECK_GROUP, 'test', factory)
    SidesMethod.calls.clear()
    plan = plan_scan(paper_casing(False), SC, PlanOptions(method='needscell'))
    assert isinstance(SidesMethod.calls[-1][1], Cell)
    assert made == [('made', None), 'closed']        # built for the default cell, closed
    assert plan.cell == Cell.identity                 # the plan names the cell it is for
    assert plan_scan(paper_casing(False), SC, PlanOptions(method='paper')).cell is None
    given = Cell()
    plan_scan(paper_casing(False), SC, PlanOptions(method='needscell'), cell_check=given)
    assert SidesMethod.calls[-1][1] is given and made == [('made', None), 'closed']
    other = object()
    plan_scan(paper_casing(False), SC, PlanOptions(method='needscell'), cell=other)
    assert made[-2:] == [('made', other), 'closed']   # built for the given cell description
