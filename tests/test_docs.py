"""The documentation is current and its references hold.

- The generated pages (``docs/parameters/*.md`` from the nodes' declaration tables, the
  transition table and the Modbus map in ``docs/io.md``) equal what the code renders now.
- Every relative link in the README and in ``docs/`` points to an existing file, and every
  ``#anchor`` to a heading of its page (GitHub's anchor rules).
- Every executable the README runs exists (``ros2 run <package> <executable>``, an installed
  ``lib/<package>/<executable>`` path, or a ``bin/`` command), and every parameter it names
  (``-p name:=value``, or a dotted parameter name in backticks) is declared by a node.
"""
from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / 'README.md'
DOCS = ROOT / 'docs'
MARKDOWN = [README, ROOT / 'docker' / 'README.md'] + sorted(DOCS.rglob('*.md'))
LINK = re.compile(r'!?\[[^\]]*\]\(([^)\s]+)(?:\s+"[^"]*")?\)')
FENCE = re.compile(r'^```.*?^```', re.M | re.S)


def _generator():
    spec = importlib.util.spec_from_file_location('gen_param_docs',
                                                  ROOT / 'tools' / 'gen_param_docs.py')
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault('gen_param_docs', module)
    spec.loader.exec_module(module)
    return module


def test_parameter_pages_are_current() -> None:
    """docs/parameters/<executable>.md equal the nodes' declaration tables."""
    gen = _generator()
    stale = [str(p.relative_to(ROOT)) for p, text in gen.pages().items()
             if not p.exists() or p.read_text() != text]
    assert not stale, f'stale parameter pages {stale}: regenerate with `{gen.COMMAND}`'


def test_every_node_has_a_parameter_page() -> None:
    """Every console script whose module declares a PARAMETERS table has its page."""
    import importlib

    gen = _generator()
    paged = {(p.package, p.executable) for p in gen.PAGES}
    nodes = set()
    for setup in sorted((ROOT / 'ros2_ws' / 'src').glob('*/setup.py')):
        for exe, module in re.findall(r"'([\w.-]+) = ([\w.]+):\w+'", setup.read_text()):
            if hasattr(importlib.import_module(module), 'PARAMETERS'):
                nodes.add((setup.parent.name, exe))
    assert nodes == paged
    assert {exe for _, exe in nodes} == {'planner_node', 'scanner_sim_node', 'io_node',
                                         'recorder'}


def test_io_docs_show_the_transition_table_and_the_modbus_map() -> None:
    """docs/io.md holds the table of IoModule's transitions and the Modbus map, as rendered."""
    from casescan_io.core.iomodule import transition_table_markdown
    from casescan_io.core.modbus import register_map_markdown

    text = (DOCS / 'io.md').read_text()
    assert transition_table_markdown() in text
    assert register_map_markdown() in text


def anchors(path: Path) -> set[str]:
    """GitHub anchors of a Markdown file's headings (duplicates get -1, -2, ...)."""
    seen: dict[str, int] = {}
    out = set()
    for line in FENCE.sub('', path.read_text()).splitlines():
        m = re.match(r'^#{1,6}\s+(.*?)\s*#*\s*$', line)
        if not m:
            continue
        slug = re.sub(r'[^\w\- ]', '', m.group(1).lower()).replace(' ', '-')
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f'{slug}-{n}')
    return out


@pytest.mark.parametrize('page', MARKDOWN, ids=[str(p.relative_to(ROOT)) for p in MARKDOWN])
def test_links_point_to_existing_files_and_anchors(page: Path) -> None:
    """Relative links resolve to a file (and heading) of the repository."""
    bad = []
    for target in LINK.findall(FENCE.sub('', page.read_text())):
        if re.match(r'^[a-z]+:', target):
            continue  # http(s), mailto: not checked here
        path_part, _, anchor = target.partition('#')
        dest = (page.parent / path_part).resolve() if path_part else page
        if not dest.exists():
            bad.append(f'{target}: no file {dest}')
        elif anchor and dest.suffix == '.md' and anchor not in anchors(dest):
            bad.append(f'{target}: no heading #{anchor} in {dest.relative_to(ROOT)}')
    assert not bad, f'{page.relative_to(ROOT)}: ' + '; '.join(bad)


def _console_scripts() -> dict[str, set[str]]:
    """Package -> its console scripts (setup.py entry points)."""
    out = {}
    for setup in sorted((ROOT / 'ros2_ws' / 'src').glob('*/setup.py')):
        names = re.findall(r"'([\w.-]+) = [\w.]+:\w+'", setup.read_text())
        out[setup.parent.name] = set(names)
    return out


def _declared_parameters() -> set[str]:
    gen = _generator()
    return {s.name for p in gen.PAGES
            for s in importlib.import_module(p.module).PARAMETERS}


def test_readme_executables_exist() -> None:
    """``ros2 run``, ``lib/<pkg>/<exe>`` and ``casescan-*`` commands of the README exist."""
    text = README.read_text()
    scripts = _console_scripts()
    runs = set(re.findall(r'ros2 run (\w+) ([\w-]+)', text))
    runs |= set(re.findall(r'lib/(casescan_\w+)/([\w-]+)', text))
    assert runs, 'the README runs no executable'
    missing = sorted(f'{pkg} {exe}' for pkg, exe in runs if exe not in scripts.get(pkg, ()))
    assert not missing, f'README runs executables that do not exist: {missing}'
    commands = set(re.findall(r'\b(casescan-[a-z]+)\b', text))
    absent = sorted(c for c in commands if not (ROOT / 'bin' / c).exists()
                    and not any(c in s for s in scripts.values()))
    assert not absent, f'README names commands that do not exist: {absent}'


def test_readme_parameters_exist() -> None:
    """Parameters the README sets (``-p name:=``) or names (``casing.height``) are declared."""
    text = README.read_text()
    declared = _declared_parameters()
    groups = {name.split('.')[0] for name in declared if '.' in name}
    named = set(re.findall(r'-p ([\w.]+):=', text))
    named |= {m for m in re.findall(r'`([a-z_]+\.[a-z_.]+)`', text)
              if m.split('.')[0] in groups and not m.endswith(('.py', '.yaml', '.md'))}
    unknown = sorted(n for n in named if n not in declared)
    assert not unknown, f'README names parameters no node declares: {unknown}'
