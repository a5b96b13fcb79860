"""One QoS table for the whole graph: `fpr_common.topics`. Every node takes its profiles from
`fpr_common.qos`, made from that table, so a publisher and a subscriber of one topic cannot
disagree (a reliable reader does not match a best-effort writer, and the link is silently dead).
This test holds the table to docs/interfaces.md, the page users read, and the named profiles to
the table."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from fpr_common import qos
from fpr_common.topics import INTERFACE_PATTERNS, INTERFACE_TOPICS, contract_for

REPO = Path(__file__).resolve().parents[1]

# named profile -> the topics it is used on
USES = {
    "SENSOR_QOS": ["/mocap/frame", "/mocap/platform/pose", "/fpr/mocap/configuration"],
    "STATE_QOS": ["/fpr/state"],
    "COMMAND_QOS": ["/fpr/drone1/command", "/fpr/drone3/command"],
    "STATUS_QOS": ["/fpr/drone2/status"],
    "PX4_HOLDS_QOS": ["/fpr/drone2/px4_holds"],
    "DIAGNOSTICS_QOS": ["/diagnostics"],
    "LOG_QOS": ["/fpr/reference", "/fpr/controller/diagnostics"],
    "TRUTH_QOS": ["/fpr/ground_truth/state"],
    "CLOCK_QOS": ["/clock"],
    "TF_QOS": ["/tf"],
    "TF_STATIC_QOS": ["/tf_static"],
    "MARKERS_QOS": ["/fpr/viz/markers"],
}
#: where "keep last 1" is the point (only the newest state, set-point or clock counts), the depth
#: is part of the contract too; elsewhere it is each endpoint's own queue
DEPTH_MATTERS = {"/fpr/state", "/fpr/drone1/command", "/fpr/drone3/command", "/clock"}


def _documented() -> dict[str, str]:
    """docs/interfaces.md's topic table: topic (with <k>, <body> as *) -> its QoS cell."""
    rows = {}
    for line in (REPO / "docs" / "interfaces.md").read_text().splitlines():
        cells = [c.strip() for c in line.split("|")]
        if len(cells) > 4 and cells[1].startswith("`/"):
            topic = re.sub(r"<[^>]+>", "*", cells[1].strip("`"))
            rows[topic] = cells[4].lower()
    return rows


@pytest.mark.parametrize("name", sorted(USES))
def test_each_named_profile_is_the_tables(name):
    prof = getattr(qos, name)
    for topic in USES[name]:
        want = contract_for(topic)
        assert want is not None, f"{topic} is not in fpr_common.topics"
        want = want[1]
        where = f"{name} on {topic}"
        rel = "reliable" if prof.reliability == ReliabilityPolicy.RELIABLE else "best_effort"
        assert rel == want.reliability, f"{where}: {rel}, table {want.reliability}"
        dur = (
            "transient_local" if prof.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
        )
        assert dur == want.durability, f"{where}: {dur}, table {want.durability}"
        assert prof.history == HistoryPolicy.KEEP_LAST, f"{where}: history {prof.history}"
        if topic in DEPTH_MATTERS:
            assert prof.depth == want.depth, f"{where}: depth {prof.depth}, table {want.depth}"


def test_the_table_is_docs_interfaces():
    documented = _documented()
    table = {**INTERFACE_TOPICS, **INTERFACE_PATTERNS}
    assert set(table) <= set(documented), set(table) - set(documented)
    for topic, (_, q) in table.items():
        cell = documented[topic]
        if q.reliability == "best_effort":
            assert "best effort" in cell or "sensor" in cell, f"{topic}: docs say {cell!r}"
        else:
            assert "reliable" in cell, f"{topic}: docs say {cell!r}"
        if q.depth == 1:
            assert "keep last 1" in cell, f"{topic}: docs say {cell!r}"


def test_a_topic_outside_the_table_is_refused():
    with pytest.raises(KeyError, match="/no/such/topic is not one of the graph's topics"):
        qos.profile("/no/such/topic")
    assert qos.profile("/fpr/state", depth=7).depth == 7
    assert qos.from_profile(qos.to_profile(INTERFACE_TOPICS["/fpr/state"][1])).depth == 1


@pytest.mark.parametrize(
    "name, topic",
    [
        ("STATE_READER_QOS", "/fpr/state"),
        ("COMMAND_READER_QOS", "/fpr/drone2/command"),
        ("PX4_HOLDS_READER_QOS", "/fpr/drone3/px4_holds"),
    ],
)
def test_the_readers_of_keep_last_1_topics_keep_a_queue(name, topic):
    """Issue 26, finding 3: on a keep-last-1 reader a second publisher's message takes the place
    of the graph's own. The readers keep READER_DEPTH, with the writers' other policies (a
    reader's depth is its own: it matches a keep-last-1 writer)."""
    prof, want = getattr(qos, name), contract_for(topic)[1]
    assert want.depth == 1 and prof.depth == qos.READER_DEPTH >= 10
    assert prof.history == HistoryPolicy.KEEP_LAST
    assert qos.from_profile(prof).reliability == want.reliability
    assert qos.from_profile(prof).durability == want.durability


def test_the_clock_reader_matches_every_clock_writer():
    """/clock's writers: fpr_sim (CLOCK_QOS: reliable, keep last 1), fpr_replay (reliable, a
    queue of 10) and `ros2 bag play --clock` (rclcpp's ClockQoS: best effort, keep last 1). A
    reliable reader does not match the last; the one reader profile, CLOCK_READER_QOS (the
    relay's), matches all three."""
    from rclpy.qos import QoSCompatibility, QoSProfile, qos_check_compatible

    from fpr_bringup.replay_node import CLOCK_PUB_QOS

    bag_play = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    writers = {"fpr_sim": qos.CLOCK_QOS, "fpr_replay": CLOCK_PUB_QOS, "ros2 bag play": bag_play}
    # (WARNING, not OK: rmw cannot judge liveliness left at the system default)
    for name, writer in writers.items():
        compatible, why = qos_check_compatible(writer, qos.CLOCK_READER_QOS)
        assert compatible != QoSCompatibility.ERROR, (name, why)
    compatible, why = qos_check_compatible(bag_play, qos.CLOCK_QOS)
    assert compatible == QoSCompatibility.ERROR and "reliab" in why.lower(), why
    reader = qos.CLOCK_READER_QOS
    assert reader.depth == 1 and reader.history == HistoryPolicy.KEEP_LAST
    assert reader.durability == DurabilityPolicy.VOLATILE


def test_the_clock_reader_is_rclpys_time_source():
    """A node with use_sim_time subscribes to /clock through rclpy's TimeSource with
    CLOCK_READER_QOS's policies (so a node's own clock and the relay's /clock reader hear the
    same writers)."""
    import rclpy
    from rclpy.parameter import Parameter

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node(
            "fpr_clock_qos_probe",
            context=ctx,
            parameter_overrides=[Parameter("use_sim_time", value=True)],
        )
        infos = node.get_subscriptions_info_by_topic("/clock")
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert len(infos) == 1, infos
    # the graph carries reliability and durability (not the reader's own queue)
    got, want = infos[0].qos_profile, qos.CLOCK_READER_QOS
    assert got.reliability == want.reliability == ReliabilityPolicy.BEST_EFFORT
    assert got.durability == want.durability == DurabilityPolicy.VOLATILE
