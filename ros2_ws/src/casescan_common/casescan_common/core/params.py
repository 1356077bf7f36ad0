"""Parameter declaration tables of the casescan nodes, and their reference pages.

ROS-free. Every node declares its parameters from one table of :class:`ParamSpec` (through
:func:`casescan_common.params.declare_parameters`), and ``tools/gen_param_docs.py`` renders
the same tables into ``docs/parameters/<executable>.md`` with :func:`reference_page`: the
descriptors and the reference have one source.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

#: ROS parameter type names (``rcl_interfaces/msg/ParameterType``), in its numbering order.
TYPE_NAMES = ('not set', 'bool', 'integer', 'double', 'string', 'byte_array', 'bool_array',
              'integer_array', 'double_array', 'string_array')


def parameter_type(value: Any) -> str:
    """Return the ROS parameter type rclpy infers from a default value (same rules).

    :param value: a default value.
    :raises TypeError: for a value no ROS parameter type holds.
    """
    if isinstance(value, bool):
        return 'bool'
    if isinstance(value, int):
        return 'integer'
    if isinstance(value, float):
        return 'double'
    if isinstance(value, str):
        return 'string'
    if isinstance(value, (list, tuple)):
        # rclpy tests the element types in this order: an empty list is a byte array
        for kind, name in ((bytes, 'byte_array'), (bool, 'bool_array'), (int, 'integer_array'),
                           (float, 'double_array'), (str, 'string_array')):
            if all(isinstance(v, kind) and (kind is bool or not isinstance(v, bool))
                   for v in value):
                return name
    raise TypeError(f'no ROS parameter type holds {value!r}')


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter: what its ``ParameterDescriptor`` says, and its default.

    :ivar name: parameter name (dots for groups: ``casing.height``).
    :ivar default: default value; its type is the parameter's type (:func:`parameter_type`).
    :ivar description: what it is, with its unit.
    :ivar range: inclusive (from, to) of a number (``FloatingPointRange`` for doubles,
        ``IntegerRange`` for integers); None for none.
    :ivar read_only: set at start-up only.
    :ivar choices: allowed string values (``additional_constraints`` 'one of: ...').
    :ivar constraints: other constraints in words (``additional_constraints``).
    """

    name: str
    default: Any
    description: str
    range: Optional[tuple[float, float]] = None
    read_only: bool = False
    choices: tuple[str, ...] = ()
    constraints: str = ''

    @property
    def type(self) -> str:
        """ROS parameter type name (``double``, ``string_array``, ...)."""
        return parameter_type(self.default)

    @property
    def additional_constraints(self) -> str:
        """The descriptor's ``additional_constraints`` text ('' when none)."""
        parts = (['one of: ' + ', '.join(self.choices)] if self.choices else []) + \
            ([self.constraints] if self.constraints else [])
        return '; '.join(parts)


def _number(value: float) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if math.isinf(value):
        return '-inf' if value < 0 else 'inf'
    text = f'{value:.6g}'
    return text if any(c in text for c in '.en') else text + '.0'


def format_value(value: Any) -> str:
    """Return a default value as written in the reference pages (Markdown code)."""
    if isinstance(value, str):
        return f"`'{value}'`"
    if isinstance(value, (list, tuple)):
        items = ', '.join(f"'{v}'" if isinstance(v, str) else _number(v) for v in value)
        return f'`[{items}]`'
    return f'`{_number(value)}`'


def _cell(text: str) -> str:
    return text.replace('|', '\\|').replace('\n', ' ')


def parameter_table(specs: Sequence[ParamSpec],
                    config: Optional[Mapping[str, Any]] = None, config_name: str = '') -> str:
    """Return the Markdown table of a node's parameters (one row per spec, in order).

    :param config: values a shipped params file sets (name -> value), shown in a column
        ``config_name`` beside the defaults; None for no such column.
    :param config_name: heading of that column (the file name).
    """
    extra = config is not None
    lines = ['| name | type | default |' + (f' `{config_name}` |' if extra else '')
             + ' range | read-only | description |',
             '|---|---|---|' + ('---|' if extra else '') + '---|---|---|']
    for s in specs:
        if s.range is not None:
            allowed = f'{_number(s.range[0])} … {_number(s.range[1])}'
        elif s.choices:
            allowed = ', '.join(f'`{c}`' for c in s.choices)
        else:
            allowed = ''
        text = s.description + (f' ({s.constraints})' if s.constraints else '')
        shipped = ''
        if extra and s.name in config:  # type: ignore[operator]
            shipped = format_value(config[s.name])  # type: ignore[index]
        lines.append(f'| `{s.name}` | {s.type} | {format_value(s.default)} |'
                     + (f' {shipped} |' if extra else '')
                     + f" {allowed} | {'yes' if s.read_only else ''} | {_cell(text)} |")
    return '\n'.join(lines) + '\n'


def reference_page(title: str, intro: str, specs: Sequence[ParamSpec], command: str,
                   config: Optional[Mapping[str, Any]] = None, config_name: str = '') -> str:
    """Return a whole generated parameter reference page (Markdown).

    :param title: page title (the executable and its node).
    :param intro: paragraphs about the node's parameters (where set, how validated).
    :param specs: the node's declaration table.
    :param command: the command that regenerates the page (named in the page).
    :param config: values of the shipped params file (see :func:`parameter_table`).
    :param config_name: the params file's name.
    """
    return (f'# {title}\n\n<!-- generated by `{command}` from the node\'s declaration table; '
            'do not edit -->\n\n' + intro.strip() + '\n\n'
            + parameter_table(specs, config, config_name))


def flatten_params_file(data: Mapping[str, Any], node: str) -> dict[str, Any]:
    """Return the parameters a ROS params file sets for ``node`` (dotted names -> values).

    Every top-level key that matches the node (``/**``, ``/**/<node>``, ``<node>``, ``/<node>``)
    contributes its ``ros__parameters``; nested mappings give dotted names.

    :param data: the parsed YAML.
    :param node: the node name (no namespace).
    """
    out: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, Mapping):
            for key, item in value.items():
                walk(f'{prefix}{key}.', item)
        else:
            out[prefix[:-1]] = value
    for key, section in data.items():
        if str(key).rstrip('/').split('/')[-1] in ('**', node) and isinstance(section, Mapping):
            walk('', section.get('ros__parameters') or {})
    return out


def check_table(specs: Sequence[ParamSpec]) -> list[str]:
    """Return the problems of a declaration table ('' names, duplicates, bad ranges/choices)."""
    problems = []
    seen: set[str] = set()
    for s in specs:
        if not s.name or s.name in seen:
            problems.append(f'parameter name {s.name!r} empty or declared twice')
        seen.add(s.name)
        if not s.description.strip():
            problems.append(f'{s.name}: no description')
        try:
            kind = s.type
        except TypeError as exc:
            problems.append(f'{s.name}: {exc}')
            continue
        if s.range is not None:
            lo, hi = s.range
            if kind not in ('integer', 'double') or not lo <= hi:
                problems.append(f'{s.name}: range {s.range} on a {kind} parameter')
            elif not lo <= s.default <= hi:
                problems.append(f'{s.name}: default {s.default!r} outside its range {s.range}')
        if s.choices and (kind != 'string' or s.default not in s.choices):
            problems.append(f'{s.name}: default {s.default!r} not one of {s.choices}')
    return problems
