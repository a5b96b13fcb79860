"""fpr_replay plays a bag's topics in order with the recorded timing scaled by `rate`, publishes
/clock from the bag's timestamps, honours start_offset_s and topic selection (issue 8)."""

from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from ament_index_python.packages import get_package_prefix
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from fpr_bringup.bag import BagMessage, BagWriter, TopicQos, playback_schedule
from fpr_msgs.msg import Configuration, State
from tests.helpers.procs import REPO_ROOT, child_env, ros_args

T0_NS = 1_000 * 1_000_000_000  # the bag starts at t = 1000 s
CFG_PERIOD_NS = 20_000_000  # 50 Hz for 2 s
STATE_PERIOD_NS = 100_000_000  # 10 Hz


def _stamp(msg, t_ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    msg.header.frame_id = "world"


def _write_bag(path: Path) -> dict[str, list[tuple[int, object]]]:
    """/fpr/mocap/configuration (100 samples) and /fpr/state (20), the sample index in the
    payload; bag timestamp = header stamp."""
    written: dict[str, list[tuple[int, object]]] = {
        "/fpr/mocap/configuration": [],
        "/fpr/state": [],
    }
    msgs = []
    for i in range(100):
        t = T0_NS + i * CFG_PERIOD_NS
        c = Configuration(joint_positions=[float(i), -0.9, -0.8], joint_names=["a", "b", "c"])
        c.platform.position.z = 0.01 * i
        c.platform.orientation.w = 1.0
        _stamp(c, t)
        msgs.append(("/fpr/mocap/configuration", t, c))
    for i in range(20):
        t = T0_NS + i * STATE_PERIOD_NS + 5_000_000
        s = State(joint_positions=[float(i)] * 3, measurement_age_s=0.001 * i)
        s.platform.orientation.w = 1.0
        _stamp(s, t)
        msgs.append(("/fpr/state", t, s))
    with BagWriter(path) as w:
        w.add_topic("/fpr/mocap/configuration", "fpr_msgs/msg/Configuration", TopicQos("reliable"))
        w.add_topic("/fpr/state", "fpr_msgs/msg/State", TopicQos("reliable", depth=1))
        for topic, t, m in msgs:
            w.write(topic, t, serialize_message(m))
            written[topic].append((t, m))
    return written


def _start_replay(*params: str) -> subprocess.Popen:
    exe = Path(get_package_prefix("fpr_bringup")) / "lib" / "fpr_bringup" / "fpr_replay"
    return subprocess.Popen(
        ros_args(exe, *params),
        env=child_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO_ROOT,
    )


@pytest.fixture()
def listener():
    """A node in its own context recording (receive monotonic time, topic, message)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("fpr_replay_listener", context=ctx)
    got: list[tuple[float, str, object]] = []
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    for topic, cls in (
        ("/fpr/mocap/configuration", Configuration),
        ("/fpr/state", State),
        ("/clock", Clock),
    ):
        node.create_subscription(
            cls, topic, lambda m, t=topic: got.append((time.monotonic(), t, m)), qos
        )
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    yield executor, got
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def _spin_until_exit(executor, proc: subprocess.Popen, timeout_s: float) -> tuple[str, str]:
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    end = time.monotonic() + 0.5  # drain what is still in flight
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    if proc.poll() is None:
        proc.kill()
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err[-3000:]
    return out, err


def test_replay_order_payload_timing_and_clock(tmp_path, listener, fields_equal):
    executor, got = listener
    written = _write_bag(tmp_path / "bag")
    # 1.5x: the 2 s bag plays in 1.33 s. At 4x (0.5 s) one 0.2 s stall of the shared machine
    # delayed half the messages (a clean-clone CI run: median lateness 0.18 s)
    rate = 1.5
    proc = _start_replay(
        f"bag:={tmp_path / 'bag'}",
        f"rate:={rate}",
        "publish_clock:=true",
        "wait_for_subscribers:=1",
        "wait_timeout_s:=20.0",
    )
    _out, err = _spin_until_exit(executor, proc, 40.0)
    by_topic: dict[str, list[tuple[float, object]]] = {}
    for t_rx, topic, m in got:
        by_topic.setdefault(topic, []).append((t_rx, m))
    for topic, exp in written.items():
        rx = by_topic.get(topic, [])
        assert len(rx) == len(exp), f"{topic}: {len(rx)} of {len(exp)} received; {err[-2000:]}"
        for (_t, m_rx), (_ts, m_exp) in zip(rx, exp, strict=True):
            fields_equal(m_exp, m_rx, topic)  # order and payload
    # timing: nothing arrives before it is due; typical lateness is small
    all_rx = sorted(
        (t_rx, ts)
        for topic, exp in written.items()
        for (t_rx, _m), (ts, _e) in zip(by_topic[topic], exp, strict=True)
    )
    t_first, ts_first = all_rx[0][0], min(ts for _, ts in all_rx)
    # against the player's own anchor (its log), not the first message's arrival nor a
    # percentile of the arrivals: one stall of the shared machine delays every message after it,
    # which made the ones before it look early (seen: "played early by 0.82 s", quiet CI run)
    anchor = re.search(r"playback starts at monotonic (\d+\.\d+) s", err)
    assert anchor, err[-2000:]
    t0 = float(anchor.group(1))
    lateness = np.sort([(t_rx - t0) - (ts - ts_first) / 1e9 / rate for t_rx, ts in all_rx])
    assert lateness[0] > -0.002, f"messages played early by {-lateness[0]} s"
    assert lateness[len(lateness) // 2] < 0.15, f"median lateness {lateness[len(lateness) // 2]} s"
    span = all_rx[-1][0] - t_first
    assert 0.4 < span < 3.0, f"2 s of bag at rate 4 took {span} s"
    # /clock: the bag's timestamps, increasing, ending at the last message's
    clocks = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for _t, m in by_topic["/clock"]]
    assert clocks == sorted(set(clocks))
    stamps = sorted({ts for exp in written.values() for ts, _ in exp})
    # every one, but for at most the first few: the player waits until its /clock publisher
    # counts our subscriber, and under load the first samples still went out before our side
    # had matched it (seen in 1 of 6 runs under two busy loops: the first two clocks)
    missed = len(stamps) - len(clocks)
    assert 0 <= missed <= 3 and clocks == stamps[missed:], (missed, clocks[:3], stamps[:3])


def test_replay_start_offset_and_topic_selection(tmp_path, listener):
    executor, got = listener
    written = _write_bag(tmp_path / "bag")
    proc = _start_replay(
        f"bag:={tmp_path / 'bag'}",
        "rate:=8.0",
        "start_offset_s:=1.0",
        "topics:=['/fpr/state']",
        "wait_for_subscribers:=1",
        "wait_timeout_s:=20.0",
    )
    _spin_until_exit(executor, proc, 40.0)
    topics = {t for _, t, _ in got}
    assert topics == {"/fpr/state"}, topics  # no configuration, no /clock
    expect = [m for ts, m in written["/fpr/state"] if ts >= T0_NS + 1_000_000_000]
    rx = [m for _, _, m in got]
    assert [m.joint_positions[0] for m in rx] == [m.joint_positions[0] for m in expect]
    assert len(rx) == 10


def test_bad_parameters_are_rejected_with_their_name(tmp_path):
    _write_bag(tmp_path / "bag")
    for params, msg in (
        ([f"bag:={tmp_path / 'nope'}"], "parameter 'bag'"),
        ([], "parameter 'bag' is required"),
        ([f"bag:={tmp_path / 'bag'}", "topics:=['/fpr/none']"], "parameter 'topics'"),
        ([f"bag:={tmp_path / 'bag'}", "rate:=0.0"], "Parameter rate out of range"),
    ):
        p = _start_replay(*params)
        _out, err = p.communicate(timeout=30)
        assert p.returncode == 2 and msg in err, (params, err[-2000:])


def test_integers_are_taken_for_double_parameters(tmp_path):
    """Issue 26, finding 11: `-p wait_timeout_s:=30` was refused (an integer for a double). It
    is taken as 30.0 now: the run gets past every double parameter to the next check (a topic
    not in the bag, exit 2 naming it)."""
    _write_bag(tmp_path / "bag")
    p = _start_replay(
        f"bag:={tmp_path / 'bag'}", "wait_timeout_s:=30", "rate:=2", "topics:=['/fpr/none']"
    )
    _out, err = p.communicate(timeout=30)
    assert p.returncode == 2 and "parameter 'topics'" in err, err[-2000:]
    assert "wait_timeout_s" not in err and "rate" not in err.replace("parameter 'topics'", "")


def test_playback_schedule_is_scaled_and_rejects_bad_rates():
    msgs = [BagMessage("/a", "std_msgs/msg/String", t, b"") for t in (5_000_000_000, 6_000_000_000)]
    assert [d for d, _ in playback_schedule(msgs, 2.0)] == [0.0, 0.5]
    assert [d for d, _ in playback_schedule(msgs, 1.0, first_ns=4_000_000_000)] == [1.0, 2.0]
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="rate"):
            list(playback_schedule(msgs, bad))
