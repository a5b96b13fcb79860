"""The MOCAP sources of `fpr_mocap`, one module each behind one interface (`MocapSource`):
`pose_topics` (PoseStamped per body), `frame_topic` (fpr_msgs/MocapFrame), `qtm` (Qualisys
QTM's real-time protocol). A source turns the lab's motion capture into frames of world ENU
body poses stamped at exposure time and hands each to the node (`take_frame`, or `emit` for
frames it grouped itself), whose core (fpr_estimator.mocap_core) does the rest. No rclpy: a
source uses the node it is given.
"""

from __future__ import annotations

from typing import Protocol

from fpr_estimator.mocap_sources.frame_topic import FrameTopic
from fpr_estimator.mocap_sources.pose_topics import PoseTopics
from fpr_estimator.mocap_sources.qtm import Qtm


class MocapSource(Protocol):
    """What fpr_mocap asks of a source, built as `cls(node, bodies)`: node is the MocapNode
    (its parameters, `lock`, `stamp_window`, `core`, `quat_tol`, `now_s`, `take_frame`,
    `emit`), bodies the MOCAP body names of the robot."""

    #: the value of fpr_mocap's `source` parameter
    name: str

    def counts(self) -> dict[str, int]:
        """The source's own counters for /diagnostics (count_<key>)."""

    def error(self) -> str | None:
        """What went wrong with the source's link (an ERROR in /diagnostics), or None."""

    def stop(self) -> None:
        """Release threads and connections (the node is being destroyed)."""


#: the sources by the name of the `source` parameter
SOURCES: dict[str, type] = {s.name: s for s in (PoseTopics, FrameTopic, Qtm)}

__all__ = ["SOURCES", "FrameTopic", "MocapSource", "PoseTopics", "Qtm"]
