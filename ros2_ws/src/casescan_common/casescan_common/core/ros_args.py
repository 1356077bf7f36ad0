"""Command lines of ROS 2 node executables: ``--ros-args`` with remaps, params files, ``-p``.

ROS-free. The values are written as the YAML scalars rcl parses ``-p name:=value`` with, so a
string never turns into a number or a bool (``'1.0'`` stays a string) and a float never turns
into an integer (``1.0`` stays a double).
"""
from __future__ import annotations

from typing import Any, Mapping, Optional, Sequence


def yaml_scalar(value: Any) -> str:
    """Return one parameter value as a YAML scalar (bool, int, float or quoted string).

    :param value: a bool, int, float or str.
    :raises TypeError: for any other type.
    """
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    raise TypeError(f'parameter value {value!r} ({type(value).__name__}) is not a bool, '
                    'int, float or str')


def param_arg(name: str, value: Any) -> str:
    """Return the ``name:=value`` of ``-p`` for one parameter (scalars and lists of them).

    :param name: parameter name (dots for nested names: ``casing.height``).
    :param value: a bool, int, float, str, or a list/tuple of one of those.
    :raises TypeError: for another value type.
    """
    if isinstance(value, (list, tuple)):
        text = '[' + ','.join(yaml_scalar(v) for v in value) + ']'
    else:
        text = yaml_scalar(value)
    return f'{name}:={text}'


def ros_args(*, namespace: str = '', params_files: Sequence[str] = (),
             params: Optional[Mapping[str, Any]] = None,
             extra: Sequence[str] = ()) -> list[str]:
    """Return ``--ros-args`` and its arguments (empty when there is nothing to pass).

    :param namespace: node namespace (``-r __ns:=``), '' for none.
    :param params_files: ROS params files, applied in order before ``params``.
    :param params: parameter name -> value (``-p``), applied last (they win).
    :param extra: more ``--ros-args`` arguments, placed first (e.g. ``['-r', 'a:=b']``).
    """
    args = list(extra)
    if namespace:
        args += ['-r', f'__ns:={namespace}']
    for path in params_files:
        args += ['--params-file', str(path)]
    for name, value in (params or {}).items():
        args += ['-p', param_arg(name, value)]
    return ['--ros-args'] + args if args else []
