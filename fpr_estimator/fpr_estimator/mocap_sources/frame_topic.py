"""MOCAP source `frame_topic`: one fpr_msgs/MocapFrame per exposure on `frame_topic`
(fpr_sim's mocap_output: frame); no grouping and no waiting for late bodies."""

from __future__ import annotations

import numpy as np

from fpr_common import qos
from fpr_common.stamp_window import stamp_s
from fpr_estimator.bodies import check_pose
from fpr_msgs.msg import MocapFrame


class FrameTopic:
    """A subscription to whole frames (fpr_estimator.mocap_sources.MocapSource)."""

    name = "frame_topic"

    def __init__(self, node, bodies: list[str]):
        self.node = node
        self._sub = node.create_subscription(
            MocapFrame, node.frame_topic, self._on_frame, qos.SENSOR_QOS
        )

    def _on_frame(self, msg: MocapFrame) -> None:
        node = self.node
        poses, rejected = {}, {}
        if len(msg.body_names) != len(msg.poses):
            with node.lock:
                node.core.counts["malformed_frame"] += 1
                node.core.last_message = (
                    f"MocapFrame with {len(msg.body_names)} names but {len(msg.poses)} poses"
                )
            return
        for name, pose_msg in zip(msg.body_names, msg.poses, strict=True):
            p, o = pose_msg.position, pose_msg.orientation
            pose, reason = check_pose(
                np.array([p.x, p.y, p.z]), np.array([o.x, o.y, o.z, o.w]), node.quat_tol
            )
            if reason:
                rejected[name] = reason
            else:
                poses[name] = pose
        node.take_frame(stamp_s(msg.header.stamp), poses, node.now_s(), rejected)

    def counts(self) -> dict[str, int]:
        return {}

    def error(self) -> str | None:
        return None

    def stop(self) -> None:
        pass
