"""MOCAP source `pose_topics`: geometry_msgs/PoseStamped on one topic per body (standard ROS 2
MOCAP drivers, fpr_sim), grouped into one frame per stamp (FrameAssembler, pure)."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
from geometry_msgs.msg import PoseStamped

from fpr_common import qos
from fpr_common.stamp_window import stamp_s
from fpr_estimator.bodies import BodyPose, check_pose


class FrameAssembler:
    """Groups per-body poses by stamp. A frame is complete when every body seen within the last
    `expected_window_s` has arrived for its stamp, or `timeout_s` after its first pose (then the
    late bodies are missing). Stamps [s] are the MOCAP exposure times, `now_s` the arrival
    clock."""

    def __init__(self, timeout_s: float = 0.003, expected_window_s: float = 1.0):
        self.timeout_s = timeout_s
        self.window_s = expected_window_s
        self._frames: dict[float, tuple[float, dict[str, BodyPose], set[str]]] = {}
        self._last_seen: dict[str, float] = {}
        self.last_emitted_s = -math.inf
        self.counts: Counter[str] = Counter()
        self._warm = False

    def expected(self, now_s: float) -> set[str]:
        return {b for b, t in self._last_seen.items() if now_s - t <= self.window_s}

    def add(
        self, body: str, stamp_s: float, pose: BodyPose | None, now_s: float
    ) -> list[tuple[float, dict[str, BodyPose]]]:
        """Add one body's pose (None: untracked/invalid at that stamp). Returns the frames that
        became complete, oldest first."""
        self._last_seen[body] = now_s
        if stamp_s <= self.last_emitted_s:
            self.counts["late_pose"] += 1
            return self.poll(now_s)
        first, poses, seen = self._frames.setdefault(stamp_s, (now_s, {}, set()))
        if body in seen:
            self.counts["duplicate_pose"] += 1
        seen.add(body)
        if pose is not None:
            poses[body] = pose
        return self.poll(now_s)

    def poll(self, now_s: float) -> list[tuple[float, dict[str, BodyPose]]]:
        """Frames complete or timed out by now_s (call from a timer too)."""
        out = []
        exp = self.expected(now_s)
        for stamp in sorted(self._frames):
            first, poses, seen = self._frames[stamp]
            # until one frame has timed out, the set of bodies to expect is not known yet
            if (self._warm and exp <= seen) or now_s - first >= self.timeout_s:
                if not exp <= seen:
                    self.counts["frame_timeout"] += 1
                self._warm = True
                out.append((stamp, poses))
        for stamp, _ in out:
            del self._frames[stamp]
        if out:
            newest = out[-1][0]
            # an older stamp still waiting can never be published in order: drop it
            for stamp in [s for s in self._frames if s < newest]:
                del self._frames[stamp]
                self.counts["frame_superseded"] += 1
            self.last_emitted_s = newest
        return out


class PoseTopics:
    """One subscription per body on `topic_format` (fpr_estimator.mocap_sources.MocapSource);
    a frame is complete when every body's pose with its stamp came, or frame_timeout_s after
    its first one."""

    name = "pose_topics"

    def __init__(self, node, bodies: list[str]):
        self.node = node
        self.assembler = FrameAssembler(timeout_s=node.frame_timeout_s)
        self._subs = [
            node.create_subscription(
                PoseStamped,
                node.topic_format.format(body=b),
                lambda msg, b=b: self._on_pose(b, msg),
                qos.SENSOR_QOS,
            )
            for b in bodies
        ]
        self._poll_timer = node.create_timer(max(node.frame_timeout_s / 2, 5e-4), self._poll)

    def _on_pose(self, body: str, msg: PoseStamped) -> None:
        node = self.node
        p, o = msg.pose.position, msg.pose.orientation
        pose, reason = check_pose(
            np.array([p.x, p.y, p.z]), np.array([o.x, o.y, o.z, o.w]), node.quat_tol
        )
        now = node.now_s()
        stamp = stamp_s(msg.header.stamp)
        with node.lock:
            if node.stamp_window.check(stamp, now):
                return  # counted; never reaches the frames' order (assembler.last_emitted_s)
            if reason:
                node.core.counts[reason] += 1
            node.emit(self.assembler.add(body, stamp, pose, now), now)

    def _poll(self) -> None:
        now = self.node.now_s()
        with self.node.lock:
            self.node.emit(self.assembler.poll(now), now)

    def counts(self) -> dict[str, int]:
        return dict(self.assembler.counts)

    def error(self) -> str | None:
        return None

    def stop(self) -> None:
        pass
