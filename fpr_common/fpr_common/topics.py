"""The graph's topics and the QoS their publishers offer: the one table of docs/interfaces.md.

Pure Python (no rclpy): the bag recorder, the report and the tests read it as data;
`fpr_common.qos` turns its entries into rclpy profiles for the nodes.
"""

from __future__ import annotations

from dataclasses import dataclass
from fnmatch import fnmatchcase


@dataclass(frozen=True)
class TopicQos:
    """A topic's QoS as the graph uses it. reliability: "reliable" | "best_effort";
    durability: "volatile" | "transient_local"; depth: the keep-last queue."""

    reliability: str = "reliable"
    durability: str = "volatile"
    depth: int = 10


#: sensor data (MOCAP): a late sample is worthless, best effort
SENSOR = TopicQos("best_effort", "volatile", 10)
#: logs and records (reference, diagnostics, ground truth): reliable, a queue of 10
RELIABLE_10 = TopicQos("reliable", "volatile", 10)
#: where only the newest counts (the state, the commands, /clock): reliable, keep last 1
RELIABLE_1 = TopicQos("reliable", "volatile", 1)

#: topics with fixed names: topic -> (msgtype, QoS their publisher offers)
INTERFACE_TOPICS: dict[str, tuple[str, TopicQos]] = {
    "/fpr/mocap/configuration": ("fpr_msgs/msg/Configuration", SENSOR),
    "/mocap/frame": ("fpr_msgs/msg/MocapFrame", SENSOR),
    "/fpr/state": ("fpr_msgs/msg/State", RELIABLE_1),
    "/fpr/reference": ("fpr_msgs/msg/Reference", RELIABLE_10),
    "/fpr/controller/diagnostics": ("fpr_msgs/msg/ControllerDiagnostics", RELIABLE_10),
    "/fpr/ground_truth/state": ("fpr_msgs/msg/State", RELIABLE_10),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", RELIABLE_10),
    "/clock": ("rosgraph_msgs/msg/Clock", RELIABLE_1),
    # fpr_viz (docs/visualization.md): the robot's frames and markers, for RViz and Foxglove
    "/tf": ("tf2_msgs/msg/TFMessage", TopicQos("reliable", "volatile", 100)),
    # what tf2's static broadcaster offers: late joiners (a recorder, RViz) still get it
    "/tf_static": ("tf2_msgs/msg/TFMessage", TopicQos("reliable", "transient_local", 1)),
    "/fpr/viz/markers": ("visualization_msgs/msg/MarkerArray", RELIABLE_10),
}
#: topics named per body or drone, as glob patterns
INTERFACE_PATTERNS: dict[str, tuple[str, TopicQos]] = {
    "/mocap/*/pose": ("geometry_msgs/msg/PoseStamped", SENSOR),
    "/fpr/drone*/command": ("fpr_msgs/msg/DroneCommand", RELIABLE_1),
    # px4_setpoint_barrier: the newest command stamp PX4 holds (the relay's; fpr_sim waits on it)
    "/fpr/drone*/px4_holds": ("std_msgs/msg/Header", RELIABLE_1),
    # reliable, and the writer keeps 5 s at status_rate_hz 10, so the recorder gets every one
    # through a stall of its own or a lost datagram (repaired after the reader hears of it, at
    # the latest Fast DDS's 3 s heartbeat period); keeping 5 lost 3 of 239 in a loaded flight.
    # Transient local: a reader matched late (the recorder's discovery of the writer the relay
    # makes at configure took 1 s once, on a quiet machine) gets them from the writer's history.
    # The director reads them best effort, volatile
    "/fpr/drone*/status": (
        "fpr_msgs/msg/DroneStatus",
        TopicQos("reliable", "transient_local", 50),
    ),
}


def contract_for(topic: str) -> tuple[str, TopicQos] | None:
    """(msgtype, offered QoS) of `topic` in the table, None for a topic not in it."""
    if topic in INTERFACE_TOPICS:
        return INTERFACE_TOPICS[topic]
    for pat, val in INTERFACE_PATTERNS.items():
        if fnmatchcase(topic, pat):
            return val
    return None


def topic_qos(topic: str) -> TopicQos:
    """The QoS of `topic` in the table; KeyError naming the topic when it is not there."""
    found = contract_for(topic)
    if found is None:
        raise KeyError(f"{topic} is not one of the graph's topics (fpr_common.topics)")
    return found[1]
