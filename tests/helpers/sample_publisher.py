"""Child process for test_msgs_roundtrip: publishes every sample message at 20 Hz until killed
or until `duration` seconds have passed (argv[1], default 20)."""

import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

from tests.helpers.msg_samples import samples


def main() -> None:
    duration = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
    rclpy.init()
    node = rclpy.create_node("fpr_sample_publisher")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    msgs = samples()
    pubs = {topic: node.create_publisher(type(m), topic, qos) for topic, m in msgs.items()}
    end = time.monotonic() + duration
    while time.monotonic() < end:
        for topic, m in msgs.items():
            pubs[topic].publish(m)
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
