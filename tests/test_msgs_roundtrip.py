"""Each fpr_msgs message goes through a real publisher in another process and a real subscriber
here, and arrives with every field intact (issue 2)."""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

from tests.helpers.msg_samples import samples
from tests.helpers.procs import spawn_python


@pytest.fixture()
def ros_node():
    rclpy.init()
    node = rclpy.create_node("fpr_roundtrip_subscriber")
    yield node
    node.destroy_node()
    rclpy.shutdown()


def test_every_message_roundtrips_between_processes(ros_node):
    expected = samples()
    received: dict[str, object] = {}
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    for topic, msg in expected.items():
        ros_node.create_subscription(
            type(msg), topic, lambda m, t=topic: received.setdefault(t, m), qos
        )
    pub = spawn_python(["-m", "tests.helpers.sample_publisher", "30"])
    try:
        deadline = time.monotonic() + 30.0
        while len(received) < len(expected) and time.monotonic() < deadline:
            rclpy.spin_once(ros_node, timeout_sec=0.1)
            assert pub.poll() is None or len(received) == len(expected), pub.communicate()
    finally:
        pub.terminate()
        out, err = pub.communicate(timeout=10)
    missing = set(expected) - set(received)
    assert not missing, f"never received {missing}; publisher stderr: {err[-2000:]}"
    for topic, msg in expected.items():
        got = received[topic]
        # generated messages compare field by field (arrays included)
        assert got == msg, f"{topic}: {got} != {msg}"
    # a spot check that equality is not vacuous
    assert received["/fpr_test/drone_command"].thrust_n == pytest.approx(12.75)
    assert list(received["/fpr_test/controller_diagnostics"].thrust_saturated) == [
        False,
        False,
        True,
    ]
