"""Declare a node's parameters from its table of :class:`~casescan_common.core.params.ParamSpec`.

One declaration path for every node: the descriptor carries the description, the range
(``FloatingPointRange`` / ``IntegerRange``), ``read_only`` and the constraints of the spec;
the type is inferred by rclpy from the default, as :func:`~.core.params.parameter_type` says.
"""
from __future__ import annotations

from typing import Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from casescan_common.core.params import ParamSpec, check_table


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Return the ``ParameterDescriptor`` of one spec."""
    desc = ParameterDescriptor(name=spec.name, description=spec.description,
                               read_only=spec.read_only,
                               additional_constraints=spec.additional_constraints)
    if spec.range is not None:
        lo, hi = spec.range
        if spec.type == 'integer':
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                            to_value=float(hi), step=0.0)]
    return desc


def declare_parameters(node: Node, specs: Sequence[ParamSpec]) -> None:
    """Declare every parameter of ``specs`` on ``node``, in order.

    :raises ValueError: when the table itself is inconsistent (see
        :func:`~casescan_common.core.params.check_table`): a programming error.
    """
    problems = check_table(specs)
    if problems:
        raise ValueError('bad parameter table: ' + '; '.join(problems))
    for spec in specs:
        default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
        node.declare_parameter(spec.name, default, descriptor(spec))
