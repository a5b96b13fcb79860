"""fpr_record records messages published by another process into a bag that the independent
`mcap` reader decodes from the embedded schemas; SIGINT and SIGTERM both close it cleanly
(issue 8)."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

from ament_index_python.packages import get_package_prefix
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from fpr_bringup.bag import (
    SENSOR,
    TopicQos,
    contract_for,
    recording_qos,
    select_topics,
)
from tests.helpers.msg_samples import samples
from tests.helpers.procs import REPO_ROOT, child_env, ros_args, spawn_python


def _record_exe() -> str:
    return str(Path(get_package_prefix("fpr_bringup")) / "lib" / "fpr_bringup" / "fpr_record")


def _start_recorder(log: Path, *params: str) -> subprocess.Popen:
    return subprocess.Popen(
        ros_args(_record_exe(), *params),
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=log.open("w"),
        cwd=REPO_ROOT,
    )


def _wait_for(pred, timeout_s: float, what: str, procs=()) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        for p in procs:
            assert p.poll() is None, f"process exited early while waiting for {what}"
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def _decode(bag: Path) -> dict[str, list]:
    files = list(bag.glob("*.mcap"))
    assert len(files) == 1, list(bag.iterdir())
    out: dict[str, list] = {}
    with files[0].open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, obj in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, obj))
    return out


def test_recorder_processes_write_bags_mcap_decodes(tmp_path, fields_equal):
    expected = samples()
    bag_int, bag_term = tmp_path / "bag_sigint", tmp_path / "bag_sigterm"
    log_int, log_term = tmp_path / "rec_int.log", tmp_path / "rec_term.log"
    # one recorder by pattern, stopped with SIGINT; one with all:=true, stopped with SIGTERM
    rec_int = _start_recorder(
        log_int, f"output:={bag_int}", "topics:=['/fpr_test/*']", "discovery_period_s:=0.2"
    )
    rec_term = _start_recorder(log_term, f"output:={bag_term}", "all:=true")
    pub = spawn_python(["-m", "tests.helpers.sample_publisher", "40"])
    procs = (rec_int, rec_term, pub)
    try:
        for log in (log_int, log_term):
            _wait_for(
                lambda log=log: all(f"recording {t} " in log.read_text() for t in expected),
                30.0,
                f"subscriptions in {log.name}",
                procs,
            )
        time.sleep(2.0)  # ~40 publications per topic at 20 Hz
        rec_int.send_signal(signal.SIGINT)
        rec_term.send_signal(signal.SIGTERM)
        assert rec_int.wait(timeout=20) == 0, log_int.read_text()[-3000:]
        assert rec_term.wait(timeout=20) == 0, log_term.read_text()[-3000:]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    assert "closed" in log_int.read_text()
    for bag in (bag_int, bag_term):
        assert (bag / "metadata.yaml").is_file()
        decoded = _decode(bag)
        for topic, msg in expected.items():
            got = decoded.get(topic, [])
            assert len(got) >= 5, f"{bag.name}: {topic} has {len(got)} messages"
            stamps = [t for t, _ in got]
            assert stamps == sorted(stamps)
            for _t, obj in got:
                fields_equal(msg, obj, f"{bag.name}{topic}")
        # receive times are wall-clock epoch times of the recording
        assert abs(decoded["/fpr_test/state"][0][0] / 1e9 - time.time()) < 120
    # the pattern recorder recorded only the pattern's topics, all:=true more (the exclusions
    # keep /rosout and /parameter_events out)
    assert set(_decode(bag_int)) == set(expected)
    assert "/rosout" not in _decode(bag_term) and "/parameter_events" not in _decode(bag_term)


def test_bad_parameters_are_rejected_with_their_name(tmp_path):
    (tmp_path / "exists").mkdir()
    cases = [
        ([f"output:={tmp_path / 'exists'}"], "parameter 'output'"),
        ([f"output:={tmp_path / 'x'}", "topics:=['fpr/state']"], "parameter 'topics'"),
        ([f"output:={tmp_path / 'x'}", "depth:=0"], "Parameter depth out of range"),
    ]
    for params, msg in cases:
        log = tmp_path / "bad.log"
        p = _start_recorder(log, *params)
        assert p.wait(timeout=30) == 2
        assert msg in log.read_text(), log.read_text()[-2000:]
    assert not (tmp_path / "x").exists()


def test_topic_selection_and_qos_policy():
    discovered = {
        "/fpr/state": ["fpr_msgs/msg/State"],
        "/mocap/platform/pose": ["geometry_msgs/msg/PoseStamped"],
        "/fpr/drone2/command": ["fpr_msgs/msg/DroneCommand"],
        "/rosout": ["rcl_interfaces/msg/Log"],
        "/two": ["std_msgs/msg/String", "std_msgs/msg/Int32"],
        "/other": ["std_msgs/msg/String"],
    }
    from fpr_bringup.bag import DEFAULT_RECORD_TOPICS

    sel = select_topics(discovered, DEFAULT_RECORD_TOPICS, False)
    assert set(sel) == {"/fpr/state", "/mocap/platform/pose", "/fpr/drone2/command"}
    sel_all = select_topics(discovered, [], True)
    assert set(sel_all) == {*sel, "/other"}  # /rosout excluded, /two ambiguous
    assert "/rosout" in select_topics(discovered, ["/rosout"], True)  # exact name wins
    assert contract_for("/mocap/drone3/pose") == ("geometry_msgs/msg/PoseStamped", SENSOR)
    assert contract_for("/unknown") is None
    rel, be = TopicQos("reliable"), TopicQos("best_effort")
    tl = TopicQos("reliable", "transient_local")
    assert recording_qos(None, [], 100) == TopicQos("best_effort", "volatile", 100)
    assert recording_qos(rel, [], 50) == TopicQos("reliable", "volatile", 50)
    assert recording_qos(rel, [rel, be], 50).reliability == "best_effort"
    assert recording_qos(None, [rel, rel], 50).reliability == "reliable"
    assert recording_qos(None, [tl, tl], 5).durability == "transient_local"
    assert recording_qos(None, [tl, rel], 5).durability == "volatile"


def test_discovery_runs_on_the_wall_clock_with_use_sim_time(tmp_path):
    """Issue 26, finding 10: with use_sim_time the discovery timer ran on the simulated clock
    (no /clock: never), so a flight's bag missed the first ~25 DroneStatus of every drone. A
    topic that appears is subscribed within a few wall seconds with no /clock at all."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from fpr_bringup.recorder_node import RecorderNode
    from fpr_common.qos import STATUS_QOS
    from fpr_msgs.msg import DroneStatus

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    rec = peer = None
    try:
        rec = RecorderNode(
            context=ctx,
            parameter_overrides=[
                Parameter("use_sim_time", value=True),
                Parameter("output", value=str(tmp_path / "bag")),
                Parameter("all", value=True),
                Parameter("discovery_period_s", value=0.2),
            ],
        )
        peer = rclpy.create_node("fpr_discovery_peer", context=ctx)
        peer.create_publisher(DroneStatus, "/fpr_test/late_status", STATUS_QOS)
        ex.add_node(rec)
        ex.add_node(peer)
        end = time.monotonic() + 10.0
        while "/fpr_test/late_status" not in rec._subs and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert "/fpr_test/late_status" in rec._subs, sorted(rec._subs)
    finally:
        ex.shutdown()
        for n in (rec, peer):
            if n is not None:
                n.destroy_node()
        ctx.try_shutdown()
