"""Declare a node's parameters from the params.py schema and keep them valid at run time.

Imported only by the node modules (it imports rclpy and rcl_interfaces). For every
``ParamSpec`` of the node's ``ParamTable``:

* ``declare_parameter(name, default, ParameterDescriptor(description=..., additional_
  constraints=..., floating_point_range=[FloatingPointRange(from_value, to_value, step=0.0)]
  or integer_range=[IntegerRange(from_value, to_value, step=1)], read_only=...))``; values
  from ``--params-file`` / launch override the defaults; the declared set is then validated as
  a whole (cross-field checks too) and a bad file stops the node with the reason;
* ``read_only``: parameters the node reads only at start-up. rclpy's ``_apply_descriptors``
  refuses a later set with "Trying to set a read-only parameter: <name>." before any on-set
  callback, while declaring (which passes the new descriptor, so no read-only check) still
  takes the params-file / launch value;
* ``add_on_set_parameters_callback``: validates the change with ``ParamSpec.validate`` and the
  component's checks; refuses with ``SetParametersResult(successful=False, reason=...)`` whose
  reason names the parameter, value and range (rclpy's own range check runs first for scalar
  numbers and also names Min/Max);
* ``add_post_set_parameters_callback``: stores the change and hands the new configuration to
  the node (``apply``), which swaps it in at the start of its next period: no restart, no
  dropped period.

rclpy calls the on-set callback once per parameter for ``set_parameters`` and once for all with
``set_parameters_atomically``: change two parameters that must stay ordered (a min and a max)
atomically. Verified against rclpy (jazzy) ``node.py``: ``declare_parameter``,
``_apply_descriptor`` (type check, then ``_apply_integer_range`` / ``_apply_floating_point_range``,
then the on-set callbacks), ``add_on_set_parameters_callback``,
``add_post_set_parameters_callback``.
"""

from __future__ import annotations

import array
from collections.abc import Callable, Collection, Sequence
from typing import Any, Generic, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..params import ParamError, ParamSpec
from .node_params import ParamTable, descriptor_info

C = TypeVar("C")


def python_value(value: Any) -> Any:
    """A parameter value as the schema expects it (arrays -> lists of built-ins)."""
    if isinstance(value, (array.array, tuple)):
        return list(value)
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return value.tolist()
    return value


def descriptor(spec: ParamSpec, read_only: bool = False) -> ParameterDescriptor:
    """The ParameterDescriptor of one schema parameter (description, constraints, range;
    ``read_only`` for a parameter read only at start-up)."""
    info = descriptor_info(spec)
    d = ParameterDescriptor(description=info["description"],
                            additional_constraints=info["additional_constraints"],
                            read_only=bool(read_only))
    rng = info["range"]
    if rng is not None:
        kind, lo, hi = rng
        if kind == "float":
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                         step=0.0)]
        else:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    return d


def ros_default(spec: ParamSpec) -> Any:
    """The default with the type rclpy must infer (float stays float, list stays list)."""
    if spec.kind is float:
        return float(spec.default)
    if spec.kind is list:
        kind = spec.item_kind or float
        return [kind(v) for v in spec.default]
    return spec.default


class NodeParameters(Generic[C]):
    """The node's parameters, declared and guarded; ``apply(config)`` receives each change.

    ``read_only``: the names declared read-only (``True``: all of the table's).
    """

    def __init__(self, node: Node, table: ParamTable[C], apply: Callable[[C], None],
                 read_only: Collection[str] | bool = ()) -> None:
        self.node = node
        self.table = table
        self.apply = apply
        self.refused = 0
        if read_only is True:
            self.read_only: frozenset[str] = frozenset(table.specs)
        else:
            self.read_only = frozenset(read_only or ())
        unknown = self.read_only - set(table.specs)
        if unknown:
            raise ValueError(f"read-only parameters not in the table: {sorted(unknown)}")

    def declare(self) -> C:
        """Declare everything, validate the resulting set, register the callbacks.

        Raises ParamError (naming key and range) when the params file holds a bad value.
        """
        for spec in self.table.specs.values():
            self.node.declare_parameter(spec.name, ros_default(spec),
                                        descriptor(spec, spec.name in self.read_only))
        values = {name: python_value(self.node.get_parameter(name).value)
                  for name in self.table.specs}
        ok, reason, _ = self.table.check(values)
        if not ok:
            raise ParamError(f"{self.node.get_name()}: {reason}")
        self.table.commit(values)
        self.node.add_on_set_parameters_callback(self._on_set)
        self.node.add_post_set_parameters_callback(self._post_set)
        return self.table.config

    def _changes(self, params: Sequence[Parameter]) -> dict[str, Any]:
        return {p.name: python_value(p.value) for p in params if p.name in self.table.specs}

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        ok, reason, _ = self.table.check(self._changes(params))
        if not ok:
            self.refused += 1
            self.node.get_logger().warning(f"refused parameter change: {reason}")
        return SetParametersResult(successful=ok, reason=reason)

    def _post_set(self, params: list[Parameter]) -> None:
        config = self.table.commit(self._changes(params))
        if config is not None:
            self.apply(config)
