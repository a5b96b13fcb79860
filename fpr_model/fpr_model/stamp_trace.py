"""Wall-clock trace of the messages a node publishes, by their stamps (issue 8's latency).

Each row is (stamp of the published message [s], stamp of the input it answers [s], wall time
right after the publication [ns, CLOCK_MONOTONIC]). CLOCK_MONOTONIC is one clock for every
process of a machine, so traces of the nodes on one MOCAP -> set-point path join into the time
each hop took (`fpr_bringup.latency`). Recording is two list appends: cheap enough for the hot
path. No rclpy here: the relay writes the same layout from its own core.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

FORMAT = "fpr_stamp_trace/1"


class StampTrace:
    """Rows of (stamp [s], answered stamp [s], CLOCK_MONOTONIC [ns]), written to `path` as
    JSON."""

    def __init__(self, node: str, path: str | Path) -> None:
        self.node = node
        self.path = Path(path)
        self.stamp_s: list[float] = []
        self.answers_s: list[float] = []
        self.wall_ns: list[int] = []

    def record(self, stamp_s: float, answers_s: float | None = None) -> None:
        """A message stamped stamp_s (answering the input stamped answers_s) went out now."""
        self.wall_ns.append(time.monotonic_ns())
        self.stamp_s.append(stamp_s)
        self.answers_s.append(stamp_s if answers_s is None else answers_s)

    def write(self) -> None:
        write_trace(self.path, self.node, self.stamp_s, self.answers_s, self.wall_ns)


def write_trace(
    path: str | Path,
    node: str,
    stamp_s: list[float],
    answers_s: list[float],
    wall_ns: list[int],
) -> None:
    """Write a trace file (parent directories are created)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "format": FORMAT,
        "node": node,
        "clock": "CLOCK_MONOTONIC",
        "stamp_s": stamp_s,
        "answers_s": answers_s,
        "wall_ns": wall_ns,
    }
    p.write_text(json.dumps(doc))
