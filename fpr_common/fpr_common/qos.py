"""rclpy QoS profiles of the graph's topics, made from the one table in `fpr_common.topics`.

Every node takes its publishers' and subscribers' QoS from here, so a publisher and a subscriber
of one topic cannot disagree (a reliable reader does not match a best-effort writer).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from fpr_common.topics import TopicQos, topic_qos


def to_profile(q: TopicQos) -> QoSProfile:
    """TopicQos -> rclpy QoSProfile (keep last)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(q.depth),
        reliability=ReliabilityPolicy.RELIABLE
        if q.reliability == "reliable"
        else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if q.durability == "transient_local"
        else DurabilityPolicy.VOLATILE,
    )


def from_profile(q: QoSProfile) -> TopicQos:
    """rclpy QoSProfile -> TopicQos (depth at least 1)."""
    return TopicQos(
        "reliable" if q.reliability == ReliabilityPolicy.RELIABLE else "best_effort",
        "transient_local" if q.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile",
        max(1, int(q.depth)),
    )


def profile(topic: str, depth: int | None = None) -> QoSProfile:
    """The profile of one of the graph's topics; `depth` overrides the queue only (the
    reliability and durability are the contract)."""
    q = topic_qos(topic)
    return to_profile(q if depth is None else TopicQos(q.reliability, q.durability, depth))


#: /fpr/mocap/configuration, /mocap/frame, /mocap/<body>/pose
SENSOR_QOS = profile("/mocap/frame")
#: /fpr/state: reliable, keep last 1
STATE_QOS = profile("/fpr/state")
#: /fpr/drone<k>/command: reliable, keep last 1 (only the newest set-point counts)
COMMAND_QOS = profile("/fpr/drone1/command")
#: what the readers of /fpr/state and the commands keep: a second publisher's message must not
#: take the place of the graph's own before the reader takes it (keep last 1 on a topic is one
#: message from any writer). Each reader judges every message and uses the newest it accepts
#: (fpr_common.ros.take_queued); the writers keep last 1 (docs/operations.md, "Senders").
#: 50: a stranger at 400 Hz fills 10 in the 25 ms a loaded reader may not wake, and pushed the
#: graph's command out of relay1's queue (tests/test_strangers.py at load 15)
READER_DEPTH = 50
#: the controller's /fpr/state reader: STATE_QOS with READER_DEPTH
STATE_READER_QOS = profile("/fpr/state", depth=READER_DEPTH)
#: the relays' and the estimator's /fpr/drone<k>/command readers: COMMAND_QOS with READER_DEPTH
COMMAND_READER_QOS = profile("/fpr/drone1/command", depth=READER_DEPTH)
#: /fpr/drone<k>/px4_holds (the relay's set-point barrier): reliable, keep last 1
PX4_HOLDS_QOS = profile("/fpr/drone1/px4_holds")
#: fpr_sim's px4_holds reader: PX4_HOLDS_QOS with READER_DEPTH
PX4_HOLDS_READER_QOS = profile("/fpr/drone1/px4_holds", depth=READER_DEPTH)
#: /fpr/drone<k>/status: reliable, transient local; the relay keeps the last 50 (5 s at 10 Hz)
STATUS_QOS = profile("/fpr/drone1/status")
#: /diagnostics: reliable, keep last 10 (what diagnostic_aggregator subscribes with)
DIAGNOSTICS_QOS = profile("/diagnostics")
#: /fpr/reference, /fpr/controller/diagnostics: reliable, keep last 10
LOG_QOS = profile("/fpr/reference")
#: /fpr/ground_truth/*: reliable, keep last 10 (tests and reports must not miss samples)
TRUTH_QOS = profile("/fpr/ground_truth/state")
#: /clock as fpr_sim offers it: reliable, keep last 1
CLOCK_QOS = profile("/clock")
#: a /clock reader: best effort, keep last 1, what rclpy's and rclcpp's time sources subscribe
#: with (rclcpp's ClockQoS); it matches every /clock writer: fpr_sim's and fpr_replay's
#: reliable ones and `ros2 bag play --clock`'s best-effort one, which a reliable reader does not
CLOCK_READER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
#: /tf: reliable, a queue of 100 (tf2's broadcasters and listeners)
TF_QOS = profile("/tf")
#: /tf_static: reliable, transient local, keep last 1 (late joiners get it)
TF_STATIC_QOS = profile("/tf_static")
#: /fpr/viz/markers: reliable, keep last 10
MARKERS_QOS = profile("/fpr/viz/markers")
