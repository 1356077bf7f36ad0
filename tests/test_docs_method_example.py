"""The example planning method of docs/DEVELOPING.md is a working plug-in.

The code block under "Planning methods are plug-ins" is run as written, its class is put
into the method registry as an installed entry point would be, and ``plan_scan`` plans
with it and with its option set by name.
"""
import re
from pathlib import Path

import pytest

from casescan_planner.core import methods
from casescan_planner.core.casing import paper_casing
from casescan_planner.core.plan import PlanOptions, plan_scan
from casescan_planner.core.scanner import paper_scanner
from casescan_planner.errors import PlanningError

DOC = Path(__file__).resolve().parents[1] / 'docs' / 'DEVELOPING.md'


class _EntryPoint:
    def __init__(self, name, obj):
        self.name, self.value, self._obj = name, f'docs:{name}', obj

    def load(self):
        return self._obj


def _example():
    text = DOC.read_text()
    section = text[text.index('## Planning methods are plug-ins'):]
    code = re.search(r'```python\n(.*?)```', section, re.S).group(1)
    namespace = {'__name__': 'developing_example'}
    exec(compile(code, str(DOC), 'exec'), namespace)        # noqa: S102 - our own docs
    entry = re.search(r"'casescan_planner.methods': \['(\w+) = ", section).group(1)
    return namespace, entry


def test_documented_method_registers_and_plans(monkeypatch):
    namespace, name = _example()
    cls = namespace['EvenMethod']
    groups = {g: methods.entry_points(g)
              for g in (methods.METHOD_GROUP, methods.CELL_CHECK_GROUP)}
    groups[methods.METHOD_GROUP][name] = _EntryPoint(name, cls)
    monkeypatch.setattr(methods, '_groups', groups)
    monkeypatch.setattr(methods, '_methods', {})
    assert name == cls.name == 'even'
    casing, scanner = paper_casing(with_features=False), paper_scanner()
    plan = plan_scan(casing, scanner, PlanOptions(method=name))
    assert plan.method == 'even' and [r.postures for r in plan.rings] == [60, 60, 60]
    plan = plan_scan(casing, scanner, PlanOptions(method=name), method_options={'sides': 90})
    assert [r.postures for r in plan.rings] == [90, 90, 90]
    with pytest.raises(PlanningError, match=r'even.sides must be in \[3, 720\]'):
        plan_scan(casing, scanner, PlanOptions(method=name), method_options={'sides': 2})
