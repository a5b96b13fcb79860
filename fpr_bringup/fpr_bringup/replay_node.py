"""`fpr_replay`: plays a rosbag2 bag's topics with their recorded timing (what `ros2 bag play`
does, for machines without rosbag2), e.g. a recorded flight's MOCAP stream into the estimator.

Messages are published as the recorded serialized bytes (never deserialized), in the bag's time
order, each at (timestamp - first timestamp) / rate after the start; a message that is due is
never published early, a late one is published at once (lateness is logged at the end). With
publish_clock, a rosgraph_msgs/Clock carrying the message's bag timestamp is published just
before each message whose timestamp advanced the clock, so nodes with use_sim_time see the
recorded time; the bag's own /clock topic is then not replayed.

Parameters: bag (path), rate (> 0), start_offset_s (skip the first seconds of the bag), topics
(string[], empty = all), publish_clock (bool), loop (bool), wait_for_subscribers (int: before
starting, wait until every played topic has that many subscribers), wait_timeout_s, start_delay_s,
clock_lead_s (publish each new /clock this long before its messages, default 2 ms).
Publisher QoS: the QoS recorded in the bag when present (depth at least 100 so bursts at high
rates are not dropped), else docs/interfaces.md's, else reliable (a reliable writer matches
every reader); /clock reliable, keep last 10.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from fpr_bringup.bag import BagError, BagReader, TopicQos, contract_for, playback_schedule
from fpr_bringup.recorder_node import message_class
from fpr_common import params
from fpr_common.node_main import answer_help, purpose_of, stop_on_signals
from fpr_common.qos import profile, to_profile
from fpr_common.ros import integers_as_doubles

CLOCK_TOPIC = "/clock"
#: the /clock it publishes: the table's (reliable), with a queue of 10 for bursts
CLOCK_PUB_QOS = profile(CLOCK_TOPIC, depth=10)
MIN_PUBLISHER_DEPTH = 100


# name: (default, type, description with units, range)
PARAMETERS: dict[str, tuple] = {
    "bag": ("", params.S, "rosbag2 bag directory to play", None),
    "rate": (
        1.0,
        params.F,
        "playback speed factor [-] (2 = twice as fast as recorded)",
        (0.001, 1000.0),
    ),
    "start_offset_s": (
        0.0,
        params.F,
        "start this many bag seconds after the bag's first message [s]",
        (0.0, 1e7),
    ),
    "topics": ([""], params.SA, "topics to play; empty = all topics of the bag", None),
    "publish_clock": (False, params.B, "publish /clock from the bag's timestamps", None),
    "loop": (False, params.B, "play again when done", None),
    "wait_for_subscribers": (
        0,
        params.I,
        "before playing, wait until each played topic (and /clock) has this many subscribers",
        (0, 1000),
    ),
    "wait_timeout_s": (
        10.0,
        params.F,
        "give up waiting for subscribers after this wall time [s]",
        (0.0, 3600.0),
    ),
    "clock_lead_s": (
        0.002,
        params.F,
        "publish_clock: send each new /clock this much wall time before the messages it times, "
        "so subscribers take the clock first [s]",
        (0.0, 1.0),
    ),
    "start_delay_s": (
        0.0,
        params.F,
        "wall time to wait before playing, for discovery [s]",
        (0.0, 3600.0),
    ),
}


class ReplayNode(Node):
    """Plays a bag; :meth:`play` blocks until done or stopped. Raises ValueError naming the
    parameter when one is bad."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("fpr_replay", **kwargs)
        # an integer typed for a double (-p wait_timeout_s:=30) is taken as that number
        integers_as_doubles(
            self, ("rate", "start_offset_s", "wait_timeout_s", "clock_lead_s", "start_delay_s")
        )
        params.declare(self, params.from_table(PARAMETERS))
        gp = self.get_parameter
        bag = str(gp("bag").value)
        if not bag:
            raise ValueError("parameter 'bag' is required (a rosbag2 bag directory)")
        try:
            self.reader = BagReader(bag)
        except BagError as exc:
            raise ValueError(f"parameter 'bag': {exc}") from exc
        except Exception as exc:  # rosbags' own errors (corrupt bag, unknown storage)
            raise ValueError(f"parameter 'bag': cannot open {bag}: {exc}") from exc
        self.rate = float(gp("rate").value)
        self.start_offset_s = float(gp("start_offset_s").value)
        self.publish_clock = bool(gp("publish_clock").value)
        self.loop = bool(gp("loop").value)
        self.wait_for_subscribers = int(gp("wait_for_subscribers").value)
        self.wait_timeout_s = float(gp("wait_timeout_s").value)
        self.start_delay_s = float(gp("start_delay_s").value)
        self.clock_lead_s = float(gp("clock_lead_s").value)
        wanted = [t for t in gp("topics").value if t]
        in_bag = self.reader.topics
        missing = sorted(set(wanted) - set(in_bag))
        if missing:
            raise ValueError(
                f"parameter 'topics': not in the bag: {missing} (bag has {sorted(in_bag)})"
            )
        topics = wanted or sorted(in_bag)
        if self.publish_clock and CLOCK_TOPIC in topics:
            self.get_logger().info("publish_clock: the bag's own /clock is not replayed")
            topics.remove(CLOCK_TOPIC)
        if not topics:
            raise ValueError("parameter 'topics': nothing to play")
        self.topics = topics
        self._pubs: dict[str, Any] = {}
        for t in topics:
            msgtype = in_bag[t]
            try:
                cls = message_class(msgtype)
            except ImportError as exc:
                raise ValueError(f"parameter 'topics': cannot play {t}: {exc}") from exc
            self._pubs[t] = self.create_publisher(cls, t, to_profile(self._qos_for(t)))
        self._clock_pub = (
            self.create_publisher(Clock, CLOCK_TOPIC, CLOCK_PUB_QOS) if self.publish_clock else None
        )
        self.published: dict[str, int] = dict.fromkeys(topics, 0)
        self.max_lateness_s = 0.0

    def _qos_for(self, topic: str) -> TopicQos:
        recorded = self.reader.offered_qos(topic)
        if recorded:
            q = recorded[0]
            return TopicQos(
                "best_effort" if q.reliability.name == "BEST_EFFORT" else "reliable",
                "transient_local" if q.durability.name == "TRANSIENT_LOCAL" else "volatile",
                max(MIN_PUBLISHER_DEPTH, int(q.depth)),
            )
        contract = contract_for(topic)
        if contract is not None:
            c = contract[1]
            return TopicQos(c.reliability, c.durability, MIN_PUBLISHER_DEPTH)
        return TopicQos("reliable", "volatile", MIN_PUBLISHER_DEPTH)

    def _wait_for_subscribers(self, stop: threading.Event) -> None:
        if self.wait_for_subscribers <= 0:
            return
        pubs = list(self._pubs.values()) + ([self._clock_pub] if self._clock_pub else [])
        deadline = time.monotonic() + self.wait_timeout_s
        while not stop.is_set():
            lacking = [
                p.topic_name for p in pubs if p.get_subscription_count() < self.wait_for_subscribers
            ]
            if not lacking:
                return
            if time.monotonic() >= deadline:
                self.get_logger().warning(
                    f"still waiting for {self.wait_for_subscribers} subscriber(s) on {lacking} "
                    f"after {self.wait_timeout_s} s; playing anyway"
                )
                return
            time.sleep(0.02)

    def play(self, stop: threading.Event) -> None:
        """Play the bag (repeatedly with loop) until done or `stop` is set."""
        self._wait_for_subscribers(stop)
        if self.start_delay_s > 0.0:
            stop.wait(self.start_delay_s)
        start_ns = self.reader.start_time_ns + int(round(self.start_offset_s * 1e9))
        while not stop.is_set():
            self._play_once(start_ns, stop)
            if not self.loop:
                break
        self.get_logger().info(
            f"played {sum(self.published.values())} messages at rate {self.rate}: "
            + ", ".join(f"{t} {n}" for t, n in self.published.items())
            + f"; max lateness {self.max_lateness_s * 1e3:.1f} ms"
        )

    def _play_once(self, start_ns: int, stop: threading.Event) -> None:
        t0 = time.monotonic()
        # CLOCK_MONOTONIC is one clock for every process on the host: a listener measures each
        # message's lateness against this anchor
        self.get_logger().info(f"playback starts at monotonic {t0:.6f} s")
        last_clock_ns = -1
        msgs = self.reader.messages(self.topics, start_ns=start_ns)
        for due_s, m in playback_schedule(msgs, self.rate):
            if self._clock_pub is not None and m.timestamp_ns > last_clock_ns:
                # the clock goes out clock_lead_s ahead: a node that gets the clock and the data
                # together may take the data first and stamp its answer with the previous time
                # (seen: a third of a replayed estimator's states a period early)
                wait = t0 + due_s - self.clock_lead_s - time.monotonic()
                if wait > 0.0 and stop.wait(wait):
                    return
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = divmod(m.timestamp_ns, 1_000_000_000)
                self._clock_pub.publish(clock)
                last_clock_ns = m.timestamp_ns
            wait = t0 + due_s - time.monotonic()
            if wait > 0.0 and stop.wait(wait):
                return
            if stop.is_set():
                return
            self.max_lateness_s = max(self.max_lateness_s, time.monotonic() - t0 - due_s)
            self._pubs[m.topic].publish(m.data)
            self.published[m.topic] += 1


def main(args: list[str] | None = None) -> None:
    if answer_help(args, "fpr_replay", purpose_of(__doc__), params.from_table(PARAMETERS)):
        return
    # a signal stops the loop, which finishes its callback and leaves (fpr_common.node_main)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()
    try:
        node = ReplayNode()
    except (ValueError, ParameterException) as exc:
        # out-of-range or mistyped parameters come as ParameterException, naming the parameter
        print(f"fpr_replay: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)
    try:
        node.play(stop)
        # let reliable writers deliver their last samples before the participant goes away
        deadline = time.monotonic() + 2.0
        pubs = list(node._pubs.values()) + ([node._clock_pub] if node._clock_pub else [])
        for p in pubs:
            remaining = max(0.0, deadline - time.monotonic())
            p.wait_for_all_acked(Duration(seconds=remaining))
    finally:
        node.reader.close()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
