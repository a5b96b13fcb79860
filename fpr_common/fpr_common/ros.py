"""The stamp window's two ROS parameters, declared the same way by every node (the rclpy side of
fpr_common.stamp_window, which stays free of rclpy)."""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType

from fpr_common.stamp_window import REFERENCES, StampWindow

#: the default window on the wall clock [s]; the lockstep flight graph sets a few periods
DEFAULT_WINDOW_S = 0.5
_WINDOW_TEXT = (
    "input stamps further than this from this node's clock are rejected and counted "
    "(count_stamp_*) [s]: a few control periods in lockstep simulation, a fraction of a second on "
    "the wall clock (1e10: no check, for tests of other inputs)"
)
_REFERENCE_TEXT = (
    '"clock": stamps are on this node\'s clock; "tracked": they are not (a wall-clock node '
    "reading simulated stamps): judged against the last accepted stamp"
)


def stamp_window_help(default_reference: str = "clock") -> list:
    """The two parameters declare_stamp_window declares, as fpr_common.params.Param rows for a
    node's `--help`."""
    from fpr_common.params import Param

    return [
        Param(
            "stamp_window_s",
            DEFAULT_WINDOW_S,
            ParameterType.PARAMETER_DOUBLE,
            _WINDOW_TEXT,
            (1e-3, 1e10),
        ),
        Param(
            "stamp_reference",
            default_reference,
            ParameterType.PARAMETER_STRING,
            _REFERENCE_TEXT + f" (one of {', '.join(REFERENCES)})",
        ),
    ]


def declare_stamp_window(node, default_reference: str = "clock") -> StampWindow:
    """Declare `stamp_window_s` and `stamp_reference` on node; the StampWindow they describe.
    Raises ValueError naming the parameter."""
    w = node.declare_parameter(
        "stamp_window_s",
        DEFAULT_WINDOW_S,
        ParameterDescriptor(
            name="stamp_window_s",
            type=ParameterType.PARAMETER_DOUBLE,
            description=_WINDOW_TEXT,
            floating_point_range=[FloatingPointRange(from_value=1e-3, to_value=1e10, step=0.0)],
        ),
    ).value
    ref = node.declare_parameter(
        "stamp_reference",
        default_reference,
        ParameterDescriptor(
            name="stamp_reference",
            type=ParameterType.PARAMETER_STRING,
            description=_REFERENCE_TEXT,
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


def _params_files(argv: list[str]) -> list[str]:
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]


def unknown_parameters(node, argv: list[str] | None = None) -> list[str]:
    """Messages for every parameter given to node (params file, -p) that it never declared:
    ROS would ignore it, and the node would run on the default. Each names the params file that
    holds it (searched in argv's --params-file arguments, default sys.argv), the key's path in
    it, and the closest declared parameter. Call at the end of the node's __init__."""
    import sys

    import yaml

    from fpr_common.keys import unknown_key_message

    declared = set(node._parameters)
    given = [k for k in getattr(node, "_parameter_overrides", {}) if k not in declared]
    if not given:
        return []
    files = _params_files(list(sys.argv if argv is None else argv))
    out = []
    for key in sorted(given):
        where, file = f"{node.get_name()} parameter", None
        for f in files:
            try:
                data = yaml.safe_load(open(f).read()) or {}
            except (OSError, yaml.YAMLError):
                continue
            for section, body in data.items():
                if isinstance(body, dict) and key in (body.get("ros__parameters") or {}):
                    where, file = f"{section}.ros__parameters", f
        out.append(unknown_key_message(key, declared, where, file))
    return out


def refuse_unknown_parameters(node, argv: list[str] | None = None) -> None:
    """Raise ValueError when node was given a parameter it does not declare (unknown_parameters)."""
    bad = unknown_parameters(node, argv)
    if bad:
        raise ValueError("; ".join(bad))


def publishers_of(node, topic: str) -> list[str]:
    """Every publisher on `topic` the graph knows: '<namespace>/<node> (gid <hex>)', sorted.
    More than one on a command or state topic is a stranger (or a second graph): the nodes
    report the count and these names in /diagnostics (docs/operations.md, "Senders")."""
    out = []
    for info in node.get_publishers_info_by_topic(topic):
        ns = info.node_namespace.rstrip("/")
        gid = bytes(info.endpoint_gid).hex()[:16]
        out.append(f"{ns}/{info.node_name} (gid {gid})")
    return sorted(out)


def take_queued(sub) -> list:
    """Every message still queued on subscription `sub`, oldest first, taken now (from inside its
    callback: the executor then finds none left for those). A reader with a queue deeper than one
    (fpr_common.qos.READER_DEPTH) judges them all with the one it was called with and uses the
    newest it accepts: what a keep-last-1 reader would have used, without a stranger's message
    taking the place of the graph's own."""
    out = []
    with sub.handle:
        while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
            out.append(taken[0])
    return out


def integers_as_doubles(node, names) -> None:
    """Let a user type `-p wait_timeout_s:=30` for a double parameter: an integer given for one
    of `names` becomes that float before the node declares it (rclpy would refuse it as the
    wrong type). Call before declaring them."""
    from rclpy.parameter import Parameter

    overrides = getattr(node, "_parameter_overrides", {})
    for name in names:
        p = overrides.get(name)
        if p is not None and p.type_ == Parameter.Type.INTEGER:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(p.value))
