"""What every node's `main` shares: `--help` without starting anything, and a clean stop on
SIGINT/SIGTERM.

The signal handling is our own, not rclpy's: rclpy's handler shuts the context down under a
running take or publish, which raised RuntimeError/RCLError at exit and made a clean stop exit 1.
Here a signal only sets an event; the node's loop finishes its callback and leaves.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Sequence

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
