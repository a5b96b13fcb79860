"""`fpr_container`: several of a graph's nodes in one process, spun by one executor.

    fpr_container --process NAME --node PACKAGE EXECUTABLE --ros-args ... -- [--node ...]

What a component container is to rclcpp, for our rclpy nodes: each node is built with its own
command-line arguments (node name, params files, parameters, remappings; the process's global
arguments are not used), so it is the same node with the same parameters as when
`ros2 run PACKAGE EXECUTABLE --ros-args ...` starts it alone. The nodes still talk over topics,
but a message from one to another is handled in this process's executor without waking another
process: on the central computer (fpr_mocap -> fpr_estimator -> fpr_controller) that takes a
process wake-up out of every hop (docs/operations.md, "One process for the central
computer"). The graph description asks for it with a node's `process` field
(fpr_bringup.graph); fpr_fly and the launch file build this command line from it.

A composable executable's module (its console-script entry point's module) provides
``create_node(**node_kwargs) -> Node``; the node may provide ``autostart() -> bool`` (a
lifecycle node's configure/activate when its `autostart` parameter asks, False if that failed)
and ``close()`` (what its own main does before destroying it: traces, links).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import signal
import sys
import threading
from dataclasses import dataclass


class ContainerError(ValueError):
    """The container's command line or one of its nodes is unusable; the message says which."""


@dataclass(frozen=True)
class Member:
    package: str
    executable: str
    ros_args: tuple[str, ...]  # from --ros-args, without the closing --

    @property
    def label(self) -> str:
        return f"{self.package}/{self.executable}"


def parse_args(argv: list[str]) -> tuple[str, list[Member]]:
    """(process name, its nodes) from ``--process NAME --node PKG EXE --ros-args ... -- ...``."""
    process = ""
    members: list[Member] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--process":
            if i + 1 >= len(argv):
                raise ContainerError("--process: expected a name after it")
            process = argv[i + 1]
            i += 2
        elif tok == "--node":
            if i + 2 >= len(argv):
                raise ContainerError("--node: expected PACKAGE EXECUTABLE after it")
            pkg, exe = argv[i + 1], argv[i + 2]
            i += 3
            ros: list[str] = []
            if i < len(argv) and argv[i] == "--ros-args":
                j = i
                while j < len(argv) and argv[j] != "--":
                    j += 1
                ros = argv[i:j]
                i = j + 1  # past the closing -- (or the end)
            members.append(Member(pkg, exe, tuple(ros)))
        else:
            raise ContainerError(
                f"unexpected argument {tok!r} (expected --process NAME or --node PACKAGE "
                "EXECUTABLE --ros-args ... --)"
            )
    if not members:
        raise ContainerError("no --node given: nothing to run")
    return process or "fpr_container", members


def entry_module(package: str, executable: str) -> str:
    """The module of the console script `ros2 run PACKAGE EXECUTABLE` runs."""
    want = package.replace("-", "_")
    for ep in importlib.metadata.entry_points(group="console_scripts"):
        dist = ep.dist.name.replace("-", "_") if ep.dist is not None else ""
        if ep.name == executable and dist == want:
            return ep.value.split(":", 1)[0]
    raise ContainerError(f"{package}/{executable}: no such executable (is the package built?)")


def node_factory(member: Member):
    """The member's ``create_node``; a clear error when its module has none."""
    module = importlib.import_module(entry_module(member.package, member.executable))
    factory = getattr(module, "create_node", None)
    if factory is None:
        raise ContainerError(
            f"{member.label}: not composable ({module.__name__} has no create_node); "
            "run it as its own process (no `process` field in the graph)"
        )
    return factory


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] in (["-h"], ["--help"]):
        print(__doc__.strip())
        return 0
    try:
        process, members = parse_args(args)
        factories = [node_factory(m) for m in members]
    except ContainerError as exc:
        print(f"fpr_container: {exc}", file=sys.stderr)
        return 2
    # no global arguments: each node's own come with it, and a global `__node:=` would rename
    # every node of the process
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    executor = EventsExecutor()
    nodes = []
    code = 0
    try:
        for m, factory in zip(members, factories, strict=True):
            try:
                node = factory(cli_args=list(m.ros_args), use_global_arguments=False)
            except Exception as exc:  # a node's parameter error names the parameter
                print(f"fpr_container[{process}]: {m.label}: {exc}", file=sys.stderr)
                code = 2
                break
            nodes.append(node)
            executor.add_node(node)
        for node in nodes if code == 0 else []:
            start = getattr(node, "autostart", None)
            if start is not None and not start():
                print(f"fpr_container[{process}]: {node.get_name()}: autostart failed")
                code = 1
        while code == 0 and not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        for node in reversed(nodes):
            close = getattr(node, "close", None)
            if close is not None:
                close()
            executor.remove_node(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def console_main() -> None:
    sys.exit(main())


if __name__ == "__main__":
    console_main()
