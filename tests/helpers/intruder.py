"""A second publisher on the graph's topics, for the tests that inject into a flying graph
(tests/test_stamps.py, tests/test_strangers.py): a node of the test process, in a ROS context of
its own, that hears the newest message on each of its topics and publishes on them with the
writers' QoS (fpr_common.qos)."""

from __future__ import annotations

import time

from tests.test_faults import _stamp


def graph_topics(*names: str) -> dict:
    """name -> (message type, the writer's QoS) for each of the graph's topics named."""
    from fpr_common.qos import COMMAND_QOS, SENSOR_QOS, STATE_QOS
    from fpr_msgs.msg import Configuration, DroneCommand, MocapFrame, State

    known = {
        "/mocap/frame": (MocapFrame, SENSOR_QOS),
        "/fpr/mocap/configuration": (Configuration, SENSOR_QOS),
        "/fpr/state": (State, STATE_QOS),
        "/fpr/drone1/command": (DroneCommand, COMMAND_QOS),
    }
    return {n: known[n] for n in names}


class Intruder:
    """Node `node_name` subscribed and publishing on `topics` (graph_topics' names), in its own
    context, spun only by spin_once and the waits (from the caller's thread). `newest[topic]`
    holds the newest message heard by header stamp: its own copies come back to it too."""

    def __init__(self, node_name: str, topics: tuple[str, ...]) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.newest: dict = {}
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(node_name, context=self.context)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        types = graph_topics(*topics)
        self._subs = [
            self.node.create_subscription(t, name, lambda m, n=name: self._keep(n, m), q)
            for name, (t, q) in types.items()
        ]
        self.pubs = {name: self.node.create_publisher(t, name, q) for name, (t, q) in types.items()}

    def _keep(self, topic: str, msg) -> None:
        old = self.newest.get(topic)
        if old is None or _stamp(msg.header.stamp) > _stamp(old.header.stamp):
            self.newest[topic] = msg

    def spin_once(self, timeout_s: float = 0.0) -> None:
        self._executor.spin_once(timeout_sec=timeout_s)

    def wait_heard(self, timeout_s: float) -> None:
        """Spin until a message was heard on every topic; AssertionError naming what was heard."""
        end = time.monotonic() + timeout_s
        while len(self.newest) < len(self.pubs) and time.monotonic() < end:
            self.spin_once(0.05)
        assert len(self.newest) == len(self.pubs), (
            f"{self.node.get_name()} heard only {sorted(self.newest)}"
        )

    def wait_matched(self, timeout_s: float) -> None:
        """Spin until every publisher has matched a reader (so a first message is not lost), at
        most timeout_s."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and any(
            p.get_subscription_count() == 0 for p in self.pubs.values()
        ):
            self.spin_once(0.05)

    def publish(self, topic: str, msg) -> None:
        self.pubs[topic].publish(msg)

    def close(self) -> None:
        import rclpy

        self._subs = []
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> Intruder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
