"""`fpr_viz`: the robot on /tf and as markers, live, for RViz and Foxglove (docs/visualization.md).

Publishes
- /tf (tf2_msgs/TFMessage): world -> platform -> leg bodies -> drones from the state estimate
  (/fpr/state) and, in simulation, world -> truth/platform -> ... from the ground truth
  (/fpr/ground_truth/state); each transform stamped with the state it came from, and sent once
  per new state, at most `tf_rate_hz`;
- /tf_static (transient local): each leg's mount frame on the platform (and truth/'s);
- /fpr/viz/markers (visualization_msgs/MarkerArray, frame `world`), at most `markers_rate_hz`:
  the estimate (blue), the ground truth (orange), the reference /fpr/reference as a transparent
  ghost, each drone's commanded thrust (/fpr/drone<k>/command) as an arrow, 0.03 m per newton.

The drones' attitudes come from their autopilots (/fpr/drone<k>/status): the spherical joints
make them independent of q, and the simulator's per-drone truth topics are left unsubscribed
because it publishes them only to listeners, at a cost to its lockstep loop.

Off the MOCAP -> set-point path by construction: its own process, best-effort readers that keep
only the newest sample (the path's writers never wait for it), raw messages stored and decoded
only on its wall-clock timer (benchmarks/results/bench_viz_path.md measures the path with and
without it).

Parameters: robot (config/robots/<robot>.yaml), tf_rate_hz, markers_rate_hz.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from geometry_msgs.msg import Point, TransformStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from fpr_common.node_main import run_node
from fpr_common.qos import MARKERS_QOS, TF_QOS, TF_STATIC_QOS
from fpr_model.description import load_description
from fpr_msgs.msg import DroneCommand, DroneStatus, Reference, State
from fpr_viz.scene import (
    ESTIMATE_RGBA,
    REFERENCE_RGBA,
    TRUTH_PREFIX,
    TRUTH_RGBA,
    WORLD_FRAME,
    RobotScene,
    Shape,
    Transform,
)

#: newest sample only, never a wait on the publisher's side (a reliable reader makes the path's
#: writer track its acknowledgements); a best-effort reader matches reliable writers too
LATEST_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
MARKERS_TOPIC = "/fpr/viz/markers"

_KIND = {"cylinder": Marker.CYLINDER, "cube": Marker.CUBE, "arrow": Marker.ARROW}


def q_of(state: Any) -> np.ndarray:
    """q = [xi_p, h_p (x y z w), joints] of a State or Reference message."""
    p, o = state.platform.position, state.platform.orientation
    return np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w, *state.joint_positions], dtype=float)


def transform_msg(t: Transform, stamp: Any) -> TransformStamped:
    m = TransformStamped()
    m.header.stamp = stamp
    m.header.frame_id = t.parent
    m.child_frame_id = t.child
    m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = map(
        float, t.translation_m
    )
    r = m.transform.rotation
    r.x, r.y, r.z, r.w = map(float, t.q_xyzw)
    return m


def marker_msg(s: Shape, stamp: Any) -> Marker:
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = WORLD_FRAME
    m.ns, m.id, m.type, m.action = s.ns, s.id, _KIND[s.kind], Marker.ADD
    m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, s.position_m)
    o = m.pose.orientation
    o.x, o.y, o.z, o.w = map(float, s.q_xyzw)
    m.scale.x, m.scale.y, m.scale.z = map(float, s.scale_m)
    m.color.r, m.color.g, m.color.b, m.color.a = map(float, s.rgba)
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in s.points]
    return m


class VizNode(Node):
    """Thin node around :class:`fpr_viz.scene.RobotScene`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("fpr_viz", **kwargs)
        self.declare_parameter("robot", "3dsr", ParameterDescriptor(description="robot"))
        rate = FloatingPointRange(from_value=0.1, to_value=200.0)
        self.declare_parameter(
            "tf_rate_hz",
            30.0,
            ParameterDescriptor(
                description="most /tf messages per second [Hz, wall clock]",
                floating_point_range=[rate],
            ),
        )
        self.declare_parameter(
            "markers_rate_hz",
            10.0,
            ParameterDescriptor(
                description="most marker arrays per second [Hz, wall clock]",
                floating_point_range=[rate],
            ),
        )
        desc = load_description(str(self.get_parameter("robot").value))
        self.scene = RobotScene(desc)
        n = desc.n_drones
        self._raw: dict[str, bytes | None] = {}
        self._types: dict[str, type] = {}
        self._fresh: set[str] = set()
        topics = {
            "/fpr/state": State,
            "/fpr/ground_truth/state": State,
            "/fpr/reference": Reference,
        }
        for k in range(n):
            topics[f"/fpr/drone{k + 1}/command"] = DroneCommand
            topics[f"/fpr/drone{k + 1}/status"] = DroneStatus
        for topic, cls in topics.items():
            self._raw[topic] = None
            self._types[topic] = cls
            self.create_subscription(
                cls, topic, lambda data, t=topic: self._store(t, data), LATEST_QOS, raw=True
            )
        self.n = n
        self.tf_pub = self.create_publisher(TFMessage, "/tf", TF_QOS)
        self.static_pub = self.create_publisher(TFMessage, "/tf_static", TF_STATIC_QOS)
        self.markers_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, MARKERS_QOS)
        self._static_sent: set[str] = set()
        self._send_static("")
        self.tf_count = 0
        self.markers_count = 0
        # wall-clock timers: the rates bound this node's work per second of CPU, whatever the
        # simulator's speed; each message carries the simulated stamp of its sample
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        tf_period = 1.0 / float(self.get_parameter("tf_rate_hz").value)
        self.create_timer(tf_period, self._on_tf, clock=wall)
        mk_period = 1.0 / float(self.get_parameter("markers_rate_hz").value)
        self.create_timer(mk_period, self._on_markers, clock=wall)

    def _store(self, topic: str, data: bytes) -> None:
        self._raw[topic] = data
        self._fresh.add(topic)

    def _msg(self, topic: str) -> Any | None:
        data = self._raw[topic]
        return None if data is None else deserialize_message(data, self._types[topic])

    def _send_static(self, prefix: str) -> None:
        if prefix in self._static_sent:
            return
        self._static_sent.add(prefix)
        stamp = self.get_clock().now().to_msg()
        # one latched message holds every prefix's static frames (a new one replaces the old)
        msg = TFMessage()
        for p in sorted(self._static_sent):
            msg.transforms.extend(transform_msg(t, stamp) for t in self.scene.static_transforms(p))
        self.static_pub.publish(msg)

    def _attitudes(self) -> list[np.ndarray | None]:
        out: list[np.ndarray | None] = []
        for k in range(self.n):
            s = self._msg(f"/fpr/drone{k + 1}/status")
            h = None
            if s is not None:
                a = s.attitude
                v = np.array([a.x, a.y, a.z, a.w])
                h = v if np.all(np.isfinite(v)) and np.linalg.norm(v) > 0.5 else None
            out.append(h)
        return out

    def _poses(self, topic: str, attitudes):
        """(stamp, body poses) of the newest message on `topic`, None when none or not finite."""
        msg = self._msg(topic)
        if msg is None:
            return None
        try:
            return msg.header.stamp, self.scene.body_poses(q_of(msg), attitudes)
        except ValueError:
            return None  # an all-NaN or malformed sample: nothing to draw, no transform sent

    def _on_tf(self) -> None:
        new = [t for t in ("/fpr/state", "/fpr/ground_truth/state") if t in self._fresh]
        if not new:
            return
        att = self._attitudes()
        msg = TFMessage()
        for topic in new:
            self._fresh.discard(topic)
            prefix = TRUTH_PREFIX if "ground_truth" in topic else ""
            state = self._msg(topic)
            try:
                tfs = self.scene.transforms(q_of(state), att, prefix)
            except ValueError:
                continue
            if prefix:
                self._send_static(prefix)
            msg.transforms.extend(transform_msg(t, state.header.stamp) for t in tfs)
        if msg.transforms:
            self.tf_pub.publish(msg)
            self.tf_count += 1

    def _on_markers(self) -> None:
        att = self._attitudes()
        est = self._poses("/fpr/state", att)
        truth = self._poses("/fpr/ground_truth/state", att)
        ref = self._poses("/fpr/reference", att)
        if est is None and truth is None and ref is None:
            return
        stamp = (est or truth or ref)[0]
        thrusts = []
        for k in range(self.n):
            c = self._msg(f"/fpr/drone{k + 1}/command")
            thrusts.append(None if c is None else float(c.thrust_n))
        arr = MarkerArray()
        for ns, got, rgba, f in (
            ("estimate", est, ESTIMATE_RGBA, thrusts),
            ("truth", truth, TRUTH_RGBA, None),
            ("reference", ref, REFERENCE_RGBA, None),
        ):
            clear = Marker()
            clear.header.stamp = stamp
            clear.header.frame_id = WORLD_FRAME
            clear.ns, clear.action = ns, Marker.DELETEALL
            arr.markers.append(clear)
            if got is not None:
                arr.markers.extend(
                    marker_msg(s, got[0]) for s in self.scene.shapes(got[1], ns, rgba, f)
                )
        self.markers_pub.publish(arr)
        self.markers_count += 1

    def close(self) -> None:
        """What the process does before destroying the node: log what it published."""
        self.get_logger().info(
            f"published {self.tf_count} /tf and {self.markers_count} marker messages"
        )


def create_node(**node_kwargs: Any) -> VizNode:
    """For fpr_container (fpr_bringup.container): the node, built with its own arguments."""
    return VizNode(**node_kwargs)


def main(args: list[str] | None = None) -> int:
    # run_node's EventsExecutor is the cheapest per message: this node takes ~1000 messages a
    # second to use a few
    refused = (ValueError, OSError, ParameterException)  # a bad parameter or file, named
    return run_node("fpr_viz", VizNode, args, __doc__, refused=refused)


if __name__ == "__main__":
    sys.exit(main())
