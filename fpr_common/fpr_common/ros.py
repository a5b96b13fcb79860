"""The stamp window's two ROS parameters, declared the same way by every node (the rclpy side of
fpr_common.stamp_window, which stays free of rclpy)."""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType

from fpr_common.stamp_window import REFERENCES, StampWindow

#: the default window on the wall clock [s]; the lockstep flight graph sets a few periods
DEFAULT_WINDOW_S = 0.5


def declare_stamp_window(node, default_reference: str = "clock") -> StampWindow:
    """Declare `stamp_window_s` and `stamp_reference` on node; the StampWindow they describe.
    Raises ValueError naming the parameter."""
    w = node.declare_parameter(
        "stamp_window_s",
        DEFAULT_WINDOW_S,
        ParameterDescriptor(
            name="stamp_window_s",
            type=ParameterType.PARAMETER_DOUBLE,
            description="input stamps further than this from this node's clock are rejected and "
            "counted (count_stamp_*) [s]: a few control periods in lockstep simulation, a "
            "fraction of a second on the wall clock (1e10: no check, for tests of other inputs)",
            floating_point_range=[FloatingPointRange(from_value=1e-3, to_value=1e10, step=0.0)],
        ),
    ).value
    ref = node.declare_parameter(
        "stamp_reference",
        default_reference,
        ParameterDescriptor(
            name="stamp_reference",
            type=ParameterType.PARAMETER_STRING,
            description='"clock": stamps are on this node\'s clock; "tracked": they are not (a '
            "wall-clock node reading simulated stamps): judged against the last accepted stamp",
        ),
    ).value
    if ref not in REFERENCES:
        raise ValueError(
            f"parameter 'stamp_reference' = {ref!r}: expected one of {list(REFERENCES)}"
        )
    try:
        return StampWindow(float(w), str(ref))
    except ValueError as exc:
        raise ValueError(f"parameter 'stamp_window_s': {exc}") from exc
