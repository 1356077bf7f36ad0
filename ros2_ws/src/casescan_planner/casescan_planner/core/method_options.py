"""Options of a planning method, declared once with type, default, unit, range and text (ROS-free).

A method's options type is a frozen dataclass derived from :class:`MethodOptions` whose
fields are declared with :func:`option`::

    @dataclass(frozen=True)
    class MyOptions(MethodOptions):
        margin: float = option(0.01, unit='m', range=(0.0, 0.1),
                               description='Kept free at each end of a move')

The declaration is the one source of what an option is: :meth:`MethodOptions.specs` lists
:class:`OptionSpec` rows (name, type, default, unit, range, choices, description) from
which the planner node declares its ``<method>.<option>`` parameters with descriptors and
ranges, ``plan_scan`` requests are parsed (:meth:`MethodOptions.from_values`) and the
reference table is written (:func:`options_table`). Every instance is validated when it is
made (types, ranges, choices, then the class's own :meth:`MethodOptions.check`), so a
method only ever sees valid options.

Option types (:attr:`OptionSpec.type`): ``'float'``, ``'int'``, ``'bool'``, ``'str'`` and
the arrays ``'float[]'``, ``'int[]'``, ``'str[]'`` (tuples in Python). SI units.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Tuple, Type, TypeVar

from casescan_common.core.params import ParamSpec
from casescan_planner.errors import PlanningError

#: Key of an option's declaration in the dataclass field metadata.
_META = 'casescan_option'

#: Python annotation -> option type.
_TYPES = {float: 'float', int: 'int', bool: 'bool', str: 'str',
          Tuple[float, ...]: 'float[]', Tuple[int, ...]: 'int[]', Tuple[str, ...]: 'str[]'}

T = TypeVar('T', bound='MethodOptions')


@dataclass(frozen=True)
class OptionSpec:
    """Declaration of one method option.

    :param name: option name (a dataclass field; the node parameter is
        ``<method>.<name>``).
    :param type: ``'float'``, ``'int'``, ``'bool'``, ``'str'``, ``'float[]'``, ``'int[]'``
        or ``'str[]'``.
    :param default: default value (a tuple for arrays).
    :param unit: SI unit ('' for none).
    :param range: ``(lo, hi)`` inclusive bounds of a number (of each item of an array), or
        None.
    :param choices: allowed values of a string (of each item of a string array), or None.
    :param min_items: smallest number of items of an array.
    :param description: what the option does, one sentence or two.
    """

    name: str
    type: str
    default: Any
    unit: str = ''
    range: Optional[Tuple[float, float]] = None
    choices: Optional[Tuple[str, ...]] = None
    min_items: int = 0
    description: str = ''

    @property
    def is_array(self) -> bool:
        """Whether the option is an array (a tuple in Python)."""
        return self.type.endswith('[]')

    @property
    def item_type(self) -> str:
        """Type of the option or of each of its items."""
        return self.type[:-2] if self.is_array else self.type

    def param_spec(self, name: str) -> ParamSpec:
        """Return the node parameter of this option (descriptor and reference-page row).

        :param name: the parameter's name (``<method>.<option>``).
        :returns: the parameter declaration: type from the default, the unit in the
            description, the range of a number, the choices of a string (of the items of
            an array: in the constraints).
        """
        text = self.description + (f', {self.unit}' if self.unit else '')
        constraints = []
        if self.is_array:
            if self.choices:
                constraints.append('each one of: ' + ', '.join(self.choices))
            if self.range is not None:
                constraints.append(f'each in [{self.range[0]:.6g}, {self.range[1]:.6g}]')
            if self.min_items:
                constraints.append(f'at least {self.min_items} item(s)')
        return ParamSpec(name=name, default=list(self.default) if self.is_array
                         else self.default, description=text,
                         range=None if self.is_array else self.range,
                         choices=() if self.is_array or not self.choices else self.choices,
                         constraints='; '.join(constraints))

    def coerce(self, value: Any, label: str = '') -> Any:
        """Return ``value`` as this option's Python type, checked.

        Integers are accepted for floats; arrays may be lists or tuples.

        :param value: the value.
        :param label: name of the option in messages (default :attr:`name`).
        :returns: the value (float, int, bool, str or tuple of those).
        :raises PlanningError: naming the option, what is allowed and what was given.
        """
        label = label or self.name
        if self.is_array:
            if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
                raise PlanningError(f'{label} must be a list of {self.item_type}, got '
                                    f'{value!r}')
            if len(value) < self.min_items:
                raise PlanningError(f'{label} needs at least {self.min_items} item(s), got '
                                    f'{list(value)!r}')
            return tuple(self._item(v, f'{label}[{k}]') for k, v in enumerate(value))
        return self._item(value, label)

    def _item(self, value: Any, label: str) -> Any:
        """Check one scalar value (the option or one item of an array)."""
        kind = self.item_type
        if kind == 'bool':
            if not isinstance(value, bool):
                raise PlanningError(f'{label} must be true or false, got {value!r}')
            return value
        if kind == 'str':
            if not isinstance(value, str):
                raise PlanningError(f'{label} must be a string, got {value!r}')
            if self.choices is not None and value not in self.choices:
                raise PlanningError(f'{label} must be one of {list(self.choices)}, got '
                                    f'{value!r}')
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise PlanningError(f'{label} must be {"an integer" if kind == "int" else "a number"}'
                                f', got {value!r}')
        if kind == 'int':
            if isinstance(value, float):
                if not value.is_integer():
                    raise PlanningError(f'{label} must be an integer, got {value!r}')
                value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise PlanningError(f'{label} must be a finite number, got {value!r}')
        if self.range is not None and not self.range[0] <= value <= self.range[1]:
            unit = f' {self.unit}' if self.unit else ''
            raise PlanningError(f'{label} must be in [{self.range[0]:.6g}, '
                                f'{self.range[1]:.6g}]{unit}, got {value:.6g}')
        return value


def option(default: Any, *, description: str, unit: str = '',
           range: Optional[Tuple[float, float]] = None,
           choices: Optional[Tuple[str, ...]] = None, min_items: int = 0) -> Any:
    """Declare a field of a :class:`MethodOptions` dataclass (see :class:`OptionSpec`).

    :param default: default value (a tuple for arrays).
    :param description: what the option does.
    :param unit: SI unit.
    :param range: inclusive bounds of a number (of each item of an array).
    :param choices: allowed strings.
    :param min_items: smallest number of items of an array.
    :returns: a :func:`dataclasses.field` carrying the declaration.
    """
    meta = dict(description=description, unit=unit,
                range=None if range is None else (range[0], range[1]),
                choices=None if choices is None else tuple(choices), min_items=int(min_items))
    return dataclasses.field(default=default, metadata={_META: meta})


@dataclass(frozen=True)
class MethodOptions:
    """Base class of the options type of a planning method (see the module docstring).

    A method without options uses this class itself.
    """

    def __post_init__(self) -> None:
        """Validate every option, then the cross-option rules of :meth:`check`."""
        for spec in self.specs():
            label = f'{type(self).__name__}.{spec.name}'
            object.__setattr__(self, spec.name, spec.coerce(getattr(self, spec.name), label))
        self.check()

    def check(self) -> None:
        """Rules that involve more than one option (override; the default has none).

        :raises PlanningError: when the options do not fit together.
        """

    @classmethod
    def specs(cls) -> Tuple[OptionSpec, ...]:
        """Return the declarations of the options, in field order.

        :raises PlanningError: on a field not declared with :func:`option` or of a type
            options cannot have (a programming error in the method).
        """
        hints = typing.get_type_hints(cls)
        out = []
        for f in dataclasses.fields(cls):
            meta = f.metadata.get(_META)
            kind = _TYPES.get(hints.get(f.name))
            if meta is None or kind is None:
                raise PlanningError(f'{cls.__name__}.{f.name}: method options must be '
                                    'declared with option() and typed float, int, bool, '
                                    'str or Tuple[<one of those>, ...]')
            spec = OptionSpec(name=f.name, type=kind, default=f.default, **meta)
            # the default as the option's type (an int written for a float option, ...)
            out.append(dataclasses.replace(spec, default=spec.coerce(
                f.default, f'{cls.__name__}.{f.name} default')))
        return tuple(out)

    def values(self) -> Dict[str, Any]:
        """Return ``{name: value}`` of every option."""
        return {spec.name: getattr(self, spec.name) for spec in self.specs()}

    @classmethod
    def from_values(cls: Type[T], values: Mapping[str, Any], base: Optional[T] = None,
                    prefix: str = '') -> T:
        """Options with some values replaced, every given value checked.

        :param values: ``{option name: value}``; names may carry ``prefix``.
        :param base: the options the others keep their values from (default: defaults).
        :param prefix: name prefix of the options in messages and in ``values``
            (e.g. ``'optimized.'``).
        :returns: the options.
        :raises PlanningError: on an unknown name (the message lists the known ones) or a
            bad value.
        """
        specs = {s.name: s for s in cls.specs()}
        changes = {}
        for key, value in values.items():
            name = key[len(prefix):] if prefix and key.startswith(prefix) else key
            if name not in specs:
                owner = f'method {prefix[:-1]!r}' if prefix else cls.__name__
                if not specs:
                    raise PlanningError(f'unknown option {key!r}: {owner} has no options')
                raise PlanningError(f'unknown option {key!r}; the options of {owner} are '
                                    f'{[prefix + n for n in specs]}')
            changes[name] = specs[name].coerce(value, prefix + name)
        base = base if base is not None else cls()
        return dataclasses.replace(base, **changes) if changes else base


def options_table(options_type: Type[MethodOptions], prefix: str = '') -> str:
    """Markdown table of a method's options (name, type, default, unit, range, description).

    :param options_type: the options class.
    :param prefix: prefix of the names (e.g. ``'optimized.'``).
    :returns: the table ('' when the method has no options).
    """
    rows = ['| option | type | default | unit | range | description |',
            '|---|---|---|---|---|---|']
    specs = options_type.specs()
    if not specs:
        return ''
    for s in specs:
        default = list(s.default) if s.is_array else s.default
        if isinstance(default, float) or (s.is_array and s.item_type == 'float'):
            default = _fmt(default)
        allowed = (f'[{s.range[0]:.6g}, {s.range[1]:.6g}]' if s.range is not None else
                   ' / '.join(s.choices) if s.choices else '')
        rows.append(f'| `{prefix}{s.name}` | {s.type} | `{default}` | {s.unit} | {allowed} | '
                    f'{s.description} |')
    return '\n'.join(rows)


def _fmt(value: Any) -> Any:
    """Format floats (alone or in a list) with 6 significant digits."""
    if isinstance(value, list):
        return [float(f'{v:.6g}') for v in value]
    return float(f'{value:.6g}')
