"""Typed, ranged ROS parameter declarations shared by this package's nodes."""

from __future__ import annotations

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.node import Node

from fpr_common.ros import integers_as_doubles


class ParameterError(ValueError):
    """A parameter value is out of range; the message names the parameter."""


def _declare_number(node: Node, name: str, default, lo, hi, doc: str, kind: type):
    d = ParameterDescriptor(name=name, description=doc)
    if kind is float:
        d.type = ParameterType.PARAMETER_DOUBLE
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
        integers_as_doubles(node, (name,))  # -p stale_after_s:=1 is 1.0, not a type error
    else:
        d.type = ParameterType.PARAMETER_INTEGER
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    v = kind(node.declare_parameter(name, kind(default), d).value)
    if not (lo <= v <= hi):
        raise ParameterError(f"parameter {name!r} = {v} is outside [{lo}, {hi}]")
    return v


def declare_float(node: Node, name: str, default: float, lo: float, hi: float, doc: str) -> float:
    return _declare_number(node, name, default, lo, hi, doc, float)


def declare_int(node: Node, name: str, default: int, lo: int, hi: int, doc: str) -> int:
    return _declare_number(node, name, default, lo, hi, doc, int)


def declare_str(
    node: Node, name: str, default: str, doc: str, choices: tuple[str, ...] | None = None
) -> str:
    d = ParameterDescriptor(name=name, type=ParameterType.PARAMETER_STRING, description=doc)
    v = str(node.declare_parameter(name, default, d).value)
    if choices is not None and v not in choices:
        raise ParameterError(f"parameter {name!r} = {v!r}: expected one of {list(choices)}")
    return v


def declare_bool(node: Node, name: str, default: bool, doc: str) -> bool:
    d = ParameterDescriptor(name=name, type=ParameterType.PARAMETER_BOOL, description=doc)
    return bool(node.declare_parameter(name, default, d).value)


def declare_str_list(node: Node, name: str, default: list[str], doc: str) -> list[str]:
    d = ParameterDescriptor(name=name, type=ParameterType.PARAMETER_STRING_ARRAY, description=doc)
    from rclpy.parameter import Parameter

    v = node.declare_parameter(name, Parameter.Type.STRING_ARRAY if not default else default, d)
    return [str(x) for x in (v.value or [])]


def parse_mapping(name: str, items: list[str]) -> dict[str, str]:
    """["part=body", ...] -> {part: body}; a malformed item raises naming the parameter."""
    out = {}
    for it in items:
        if not it.strip():
            continue
        if "=" not in it:
            raise ParameterError(f"parameter {name!r}: item {it!r} is not 'part=body_name'")
        k, v = it.split("=", 1)
        out[k.strip()] = v.strip()
    return out


# a node's table: {name: (default, type, description, range or choices)}, type one of these;
# range (lo, hi) for F and I, the accepted values (or None) for S, None otherwise
F, I, S, B, SA = "double", "int", "string", "bool", "string[]"  # noqa: E741


def declare_table(node: Node, table: dict[str, tuple]) -> dict:
    """Declare every parameter of `table` in its order, each with the checks of declare_float,
    declare_int, declare_str (choices), declare_bool or declare_str_list; their values by name."""
    out = {}
    for name, (default, ptype, doc, extra) in table.items():
        if ptype == F:
            out[name] = declare_float(node, name, default, extra[0], extra[1], doc)
        elif ptype == I:
            out[name] = declare_int(node, name, default, extra[0], extra[1], doc)
        elif ptype == S:
            out[name] = declare_str(node, name, default, doc, choices=extra)
        elif ptype == B:
            out[name] = declare_bool(node, name, default, doc)
        elif ptype == SA:
            out[name] = declare_str_list(node, name, default, doc)
        else:
            raise ValueError(f"parameter {name}: unknown type {ptype!r}")
    return out


def help_params(table: dict[str, tuple]) -> list:
    """`table` as fpr_common.params.Param rows, for `--help` (choices named in the text)."""
    from fpr_common import params as common

    types = {F: common.F, I: common.I, S: common.S, B: common.B, SA: common.SA}
    rows = []
    for name, (default, ptype, doc, extra) in table.items():
        if ptype == S and extra:
            doc = f"{doc} (one of {', '.join(extra)})"
        rng = extra if ptype in (F, I) else None
        rows.append(common.Param(name, default, types[ptype], doc, rng))
    return rows
