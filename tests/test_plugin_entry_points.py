"""The planner's plug-ins as a user with a full ROS install gets them.

After ``make build`` (``colcon build --symlink-install``) the planning methods and the
cell check are entry points in the installed package metadata of this workspace: a fresh
Python process with the workspace's environment finds, with
``importlib.metadata.entry_points(group=...)``, exactly what each package's ``setup.py``
declares (read here from the source with ``ast``, not through setuptools), coming from
this checkout's build, and every one of them loads.
"""
import ast
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GROUPS = ('casescan_planner.methods', 'casescan_planner.cell_checks')
PACKAGES = ('casescan_planner', 'casescan_scanner_sim')

_PROBE = '''
import importlib.metadata as m, json
out = {}
for group in %r:
    rows = []
    for ep in m.entry_points(group=group):
        obj = ep.load()
        rows.append([ep.name, ep.value, ep.dist.name, str(ep.dist.locate_file('')),
                     getattr(obj, 'name', None)])
    out[group] = sorted(rows)
print(json.dumps(out))
''' % (GROUPS,)


def _declared(package):
    """``{group: [(name, value), ...]}`` from the ``setup()`` call of a package's setup.py."""
    tree = ast.parse((ROOT / 'ros2_ws' / 'src' / package / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', '') == 'setup':
            for kw in node.keywords:
                if kw.arg == 'entry_points':
                    groups = ast.literal_eval(kw.value)
                    return {g: sorted(tuple(s.strip() for s in e.split('=', 1))
                                      for e in groups.get(g, [])) for g in GROUPS}
    return {g: [] for g in GROUPS}


def test_installed_entry_points_are_the_declared_ones():
    res = subprocess.run([sys.executable, '-c', _PROBE], cwd='/', env=dict(os.environ),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    found = json.loads(res.stdout.strip().splitlines()[-1])
    for group in GROUPS:
        want = sorted((name, value, pkg) for pkg in PACKAGES
                      for name, value in _declared(pkg)[group])
        got = sorted((name, value, dist.replace('-', '_')) for name, value, dist, _, _
                     in found[group])
        assert got == want, (group, got, want)
        for name, _, _, location, attr in found[group]:
            # from this checkout's colcon build, not from another install on the path
            assert Path(location).resolve().is_relative_to((ROOT / 'ros2_ws').resolve()), \
                (name, location)
            if group == 'casescan_planner.methods':
                assert attr == name             # the class says the name it is registered as
    assert {n for n, *_ in found['casescan_planner.methods']} >= {'paper', 'model', 'optimized'}
    assert [n for n, *_ in found['casescan_planner.cell_checks']] == ['simulator']
