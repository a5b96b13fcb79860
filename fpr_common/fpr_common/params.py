"""Declarative ROS parameters: one table per node, from which the node declares its parameters
(typed, ranged, described) and from which its `--help` is printed.

A table maps each name to `(default, type, description, range)` or `(default, description,
range)` (type from the default); `type` is a rcl_interfaces ParameterType, `range` a
`(min, max)` or None. Units are in the description, in brackets. A fifth entry True makes the
parameter dynamically typed (a graph variable can give an int for a double; the node checks).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)

F = ParameterType.PARAMETER_DOUBLE
I = ParameterType.PARAMETER_INTEGER  # noqa: E741
S = ParameterType.PARAMETER_STRING
B = ParameterType.PARAMETER_BOOL
FA = ParameterType.PARAMETER_DOUBLE_ARRAY
IA = ParameterType.PARAMETER_INTEGER_ARRAY
SA = ParameterType.PARAMETER_STRING_ARRAY

TYPE_NAMES = {F: "double", I: "int", S: "string", B: "bool", FA: "double[]", IA: "int[]"}
TYPE_NAMES[SA] = "string[]"


@dataclass(frozen=True)
class Param:
    """One declared parameter."""

    name: str
    default: Any
    type: int
    description: str
    range: tuple[float, float] | None = None
    dynamic_typing: bool = False

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(name=self.name, type=self.type, description=self.description)
        d.dynamic_typing = self.dynamic_typing
        if self.range is not None and self.type == I:
            d.integer_range = [
                IntegerRange(from_value=int(self.range[0]), to_value=int(self.range[1]), step=1)
            ]
        elif self.range is not None:
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=float(self.range[0]), to_value=float(self.range[1]), step=0.0
                )
            ]
        return d


def _type_of(default: Any) -> int:
    if isinstance(default, bool):
        return B
    if isinstance(default, int):
        return I
    if isinstance(default, float):
        return F
    if isinstance(default, str):
        return S
    if isinstance(default, list | tuple) and default:
        return {bool: B, int: IA, float: FA, str: SA}.get(type(default[0]), FA)
    raise TypeError(f"cannot tell a parameter's type from its default {default!r}")


def from_table(table: Mapping[str, tuple]) -> list[Param]:
    """A node's parameter table -> its parameters, in the table's order."""
    out = []
    for name, entry in table.items():
        dynamic = False
        if len(entry) == 5:
            default, ptype, text, rng, dynamic = entry
        elif len(entry) == 4:
            default, ptype, text, rng = entry
        elif len(entry) == 3:
            default, text, rng = entry
            ptype = _type_of(default)
        else:
            raise ValueError(
                f"parameter {name}: expected (default, [type,] description, range[, dynamic])"
            )
        out.append(Param(name, default, ptype, text, rng, bool(dynamic)))
    return out


def declare(node: Any, params: list[Param], errors: list[str] | None = None) -> None:
    """Declare every parameter on `node` (rclpy Node). With `errors`, an override of the wrong
    type or out of range is appended there, naming the parameter, and the default is declared
    instead (a lifecycle node refuses to configure then); without, it raises."""
    for p in params:
        try:
            node.declare_parameter(p.name, p.default, p.descriptor())
        except Exception as exc:
            if errors is None:
                raise
            errors.append(f"parameter {p.name}: {exc}")
            node.declare_parameter(p.name, p.default, p.descriptor(), ignore_override=True)


def _default_text(value: Any) -> str:
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, str):
        return repr(value)
    return str(value)


def help_text(prog: str, purpose: str, params: list[Param] | None) -> str:
    """`--help` of a node: what it does, and each parameter with its type, default, range and
    description (units in brackets)."""
    lines = [f"usage: {prog} [--help] [--ros-args -p NAME:=VALUE ... --params-file FILE]", ""]
    lines += [purpose.strip(), ""]
    if params is None:
        return "\n".join(lines)
    lines.append("parameters:")
    for p in params:
        rng = f", in [{p.range[0]}, {p.range[1]}]" if p.range is not None else ""
        kind = TYPE_NAMES.get(p.type, str(p.type))
        lines.append(f"  {p.name} ({kind}, default {_default_text(p.default)}{rng})")
        lines.append(f"      {p.description}")
    return "\n".join(lines)
