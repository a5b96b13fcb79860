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


def declare_float(node: Node, name: str, default: float, lo: float, hi: float, doc: str) -> float:
    d = ParameterDescriptor(
        name=name,
        type=ParameterType.PARAMETER_DOUBLE,
        description=doc,
        floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)],
    )
    integers_as_doubles(node, (name,))  # -p stale_after_s:=1 is 1.0, not a type error
    v = node.declare_parameter(name, float(default), d).value
    if not (lo <= float(v) <= hi):
        raise ParameterError(f"parameter {name!r} = {v} is outside [{lo}, {hi}]")
    return float(v)


def declare_int(node: Node, name: str, default: int, lo: int, hi: int, doc: str) -> int:
    d = ParameterDescriptor(
        name=name,
        type=ParameterType.PARAMETER_INTEGER,
        description=doc,
        integer_range=[IntegerRange(from_value=lo, to_value=hi, step=1)],
    )
    v = node.declare_parameter(name, int(default), d).value
    if not (lo <= int(v) <= hi):
        raise ParameterError(f"parameter {name!r} = {v} is outside [{lo}, {hi}]")
    return int(v)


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
