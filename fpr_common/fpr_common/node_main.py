"""What every node's `main` shares: `--help` without starting anything, a clean stop on
SIGINT/SIGTERM, and (run_node) the process around a node spun until then.

The signal handling is our own, not rclpy's: rclpy's handler shuts the context down under a
running take or publish, which raised RuntimeError/RCLError at exit and made a clean stop exit 1.
Here a signal only sets an event; the node's loop finishes its callback and leaves.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from fpr_common.params import Param, help_text


def help_requested(argv: Sequence[str] | None) -> bool:
    """True when `-h` or `--help` comes before any `--ros-args` section."""
    args = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in args:
        args = args[: args.index("--ros-args")]
    return "-h" in args or "--help" in args


def answer_help(
    argv: Sequence[str] | None, prog: str, purpose: str, params: list[Param] | None = None
) -> bool:
    """Print the node's help and return True when it was asked for (the caller then returns
    without starting the node); else False."""
    if not help_requested(argv):
        return False
    print(help_text(prog, purpose, params))
    return True


def purpose_of(module_doc: str | None) -> str:
    """The first paragraph of a module docstring: what the executable is for."""
    return (module_doc or "").strip().split("\n\n")[0]


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM (rclpy must be initialised with
    SignalHandlerOptions.NO so that it does not install its own)."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def interrupt_on_signals() -> None:
    """SIGINT and SIGTERM raise KeyboardInterrupt in the main thread, for a node whose main
    thread runs a sequence (the director) and must unwind it with the context still valid (rclpy
    initialised with SignalHandlerOptions.NO)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _interrupt)


def run_node(
    prog: str,
    make_node: Callable[[], Any],
    args: Sequence[str] | None,
    module_doc: str | None,
    params: list[Param] | None = None,
    *,
    refused: tuple[type[BaseException], ...] = (),
    timeout_s: float = 0.1,
) -> int:
    """A node's process, returning its exit code. `--help` is answered (the purpose from
    module_doc, params) without starting anything. Else rclpy is initialised without its own
    signal handlers (stop_on_signals) and the node made by make_node(): an exception of
    `refused` (a bad parameter) is printed as "<prog>: <error>" on stderr, exit 2. The node's
    optional hooks, as fpr_container calls them: autostart() -> bool (False, a failed
    configure/activate: exit 1), running() -> bool (False: its work is done), close() (before
    it is destroyed). It spins until SIGINT/SIGTERM or running() is False (exit 0)."""
    if answer_help(args, prog, purpose_of(module_doc), params):
        return 0
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()
    try:
        node = make_node()
    except refused as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except BaseException:
        rclpy.try_shutdown()
        raise
    # the EventsExecutor: ~1/4 of the SingleThreadedExecutor's cost per message (that one
    # rebuilds and walks a wait set of every subscription on each wake-up: ~200 us a message in
    # a flight); callbacks run in arrival order. spin_once in a loop: its spin() busy-waits in
    # rclpy 7.1.6, and the loop sees the stop event.
    executor = EventsExecutor()
    executor.add_node(node)
    autostart = getattr(node, "autostart", None)
    running = getattr(node, "running", None)
    code = 0
    try:
        if autostart is not None and not autostart():
            code = 1
        while code == 0 and not stop.is_set() and rclpy.ok():
            if running is not None and not running():
                break
            executor.spin_once(timeout_sec=timeout_s)
    finally:
        close = getattr(node, "close", None)
        if close is not None:
            close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return code
