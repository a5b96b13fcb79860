"""tf2_msgs is Jazzy's: built in the workspace from geometry2's jazzy definition when no system
ROS provides it (third_party/), the system's otherwise; its type hash is Jazzy's."""

from __future__ import annotations

import json
import os
from pathlib import Path

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from rosbags.typesys import Stores, get_typestore

REPO = Path(__file__).resolve().parents[1]
#: tf2_msgs/msg/TFMessage's RIHS01 hash in ROS 2 Jazzy (what a Jazzy node announces on /tf)
JAZZY_TFMESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def _installed_hash(pkg: str, msg: str) -> str:
    d = json.loads((Path(get_package_share_directory(pkg)) / "msg" / f"{msg}.json").read_text())
    (entry,) = [h for h in d["type_hashes"] if h["type_name"] == f"{pkg}/msg/{msg}"]
    return entry["hash_string"]


def test_tfmessage_type_hash_is_jazzys():
    assert _installed_hash("tf2_msgs", "TFMessage") == JAZZY_TFMESSAGE_HASH
    # and what an independent implementation computes from its own Jazzy definitions
    assert get_typestore(Stores.ROS2_JAZZY).hash_rihs01("tf2_msgs/msg/TFMessage") == (
        JAZZY_TFMESSAGE_HASH
    )


def test_tf2_msgs_comes_from_the_workspace_only_without_a_system_ros():
    prefix = Path(get_package_prefix("tf2_msgs")).resolve()
    system = (
        os.environ.get("ROS_DISTRO") == "jazzy" and Path("/opt/ros/jazzy/share/tf2_msgs").is_dir()
    )
    if system:
        assert prefix == Path("/opt/ros/jazzy")
    else:
        assert prefix == (REPO / "install").resolve()


def test_the_python_type_is_usable():
    from geometry_msgs.msg import TransformStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from tf2_msgs.msg import TFMessage

    t = TransformStamped()
    t.header.frame_id, t.child_frame_id = "world", "platform"
    t.transform.translation.z = 0.8
    back = deserialize_message(serialize_message(TFMessage(transforms=[t])), TFMessage)
    assert back.transforms[0].child_frame_id == "platform"
    assert back.transforms[0].transform.translation.z == 0.8


def test_the_viewer_configs_name_what_the_graph_publishes():
    """config/viz: the RViz config's fixed frame and marker topic, and every topic and field the
    Foxglove layout plots, exist (a renamed field would leave an empty plot, silently)."""
    import re

    import yaml

    from fpr_bringup.bag import INTERFACE_TOPICS
    from fpr_bringup.recorder_node import message_class
    from fpr_viz.scene import WORLD_FRAME
    from fpr_viz.viz_node import MARKERS_TOPIC

    rviz = yaml.safe_load((REPO / "config" / "viz" / "fpr.rviz").read_text())
    vm = rviz["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == WORLD_FRAME
    (markers,) = [d for d in vm["Displays"] if d["Class"].endswith("/MarkerArray")]
    assert markers["Topic"]["Value"] == MARKERS_TOPIC
    layout = json.loads((REPO / "config" / "viz" / "foxglove_layout.json").read_text())
    three_d = layout["configById"]["3D!fpr"]
    assert set(three_d["topics"]) <= set(INTERFACE_TOPICS)
    paths = [p["value"] for c in layout["configById"].values() for p in c.get("paths", [])]
    assert len(paths) == 12
    for path in paths:
        m = re.fullmatch(r"(/[\w/]+)\.(\w+)\[(\d+)\]", path)
        assert m, path
        topic, field, index = m.group(1), m.group(2), int(m.group(3))
        msg = message_class(INTERFACE_TOPICS[topic][0])()
        assert hasattr(msg, field), path
        assert index < 9  # n_q of the 3-DSR: error[0..8]; thrust_n[0..2]
