"""`fpr_record`: records topics into a rosbag2 bag with MCAP storage (what `ros2 bag record -s mcap`
does, for machines without rosbag2).

Subscribes raw (serialized CDR, never deserialized) to the topics of docs/interfaces.md by default,
or to the names/glob patterns in `topics`, or to every topic (`all: true`, minus `exclude`); the
graph is polled every `discovery_period_s` for new topics. Each message is stored with its
receive time on the node's clock (wall time; sim time with use_sim_time, as `ros2 bag record
--use-sim-time`). On SIGINT/SIGTERM, or after `duration_s`, the bag is closed cleanly (MCAP
summary + metadata.yaml), so `ros2 bag info` opens it.

Parameters: output (bag directory, must not exist; default fpr_bag_<date>_<time>), topics
(string[]), all (bool), exclude (string[]), depth (int, reader queue), robot (its drones' topics
subscribed at once), discovery_period_s (float), duration_s (float, 0 = until stopped).
"""

from __future__ import annotations

import importlib
import math
import sys
import time
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from fpr_bringup.bag import (
    DEFAULT_EXCLUDE,
    DEFAULT_RECORD_TOPICS,
    INTERFACE_PATTERNS,
    INTERFACE_TOPICS,
    BagError,
    BagWriter,
    TopicQos,
    contract_for,
    is_pattern,
    make_typestore,
    recording_qos,
    select_topics,
)
from fpr_common import params
from fpr_common.node_main import run_node
from fpr_common.qos import from_profile, to_profile
from fpr_common.ros import refuse_unknown_parameters


def message_class(msgtype: str) -> type:
    """The rclpy message class of "pkg/msg/Type" (raises ImportError naming the type)."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise ImportError(f"cannot import message type {msgtype!r}: {exc}") from exc


# name: (default, type, description with units, range)
PARAMETERS: dict[str, tuple] = {
    "output": ("", params.S, "bag directory to create (must not exist); '' = dated name", None),
    "topics": (
        DEFAULT_RECORD_TOPICS,
        params.SA,
        "topic names or glob patterns to record (default: docs/interfaces.md)",
        None,
    ),
    "all": (False, params.B, "record every topic of the graph (minus `exclude`)", None),
    "exclude": (DEFAULT_EXCLUDE, params.SA, "glob patterns never recorded by `all`", None),
    "depth": (100, params.I, "subscription queue depth per topic [messages]", (1, 100000)),
    "robot": (
        "",
        params.S,
        "robot description: its drones' topics (/fpr/drone<k>/...) are subscribed at once, "
        "before their publishers exist ('': when discovered)",
        None,
    ),
    "discovery_period_s": (
        1.0,
        params.F,
        "period of the graph polling for new topics [s]",
        (0.05, 60.0),
    ),
    "duration_s": (
        0.0,
        params.F,
        "stop recording after this wall time [s]; 0 = until SIGINT/SIGTERM",
        (0.0, 1e7),
    ),
}


class RecorderNode(Node):
    """Thin node around :class:`fpr_bringup.bag.BagWriter`; raises ValueError naming the
    parameter when one is bad."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("fpr_recorder", **kwargs)
        params.declare(self, params.from_table(PARAMETERS))
        refuse_unknown_parameters(self)  # ValueError: a misspelt parameter is not ignored
        out = str(self.get_parameter("output").value)
        if not out:
            out = time.strftime("fpr_bag_%Y_%m_%d-%H_%M_%S")
        self._topics = [str(t) for t in self.get_parameter("topics").value]
        self._all = bool(self.get_parameter("all").value)
        self._exclude = [str(t) for t in self.get_parameter("exclude").value]
        self._depth = int(self.get_parameter("depth").value)
        self.duration_s = float(self.get_parameter("duration_s").value)
        self._end_s: float | None = None
        bad = [t for t in self._topics if not t.startswith("/") and not is_pattern(t)]
        if bad:
            raise ValueError(f"parameter 'topics': names must be absolute ('/...'): {bad}")
        if not self._topics and not self._all:
            raise ValueError("parameter 'topics' is empty and 'all' is false: nothing to record")
        try:
            self.writer = BagWriter(out, typestore=make_typestore())
        except BagError as exc:
            raise ValueError(f"parameter 'output': {exc}") from exc
        self.get_logger().info(f"recording into {self.writer.path}")
        # names subscribed at once, before any publisher exists: the contract's fixed names,
        # and with a robot its drones' (a relay active before discovery found its status
        # topic published DroneStatus the bag never had)
        self._early = {n: t for n, (t, _) in INTERFACE_TOPICS.items() if n in self._topics}
        robot = str(self.get_parameter("robot").value)
        if robot:
            from fpr_model.description import load_description

            n_drones = len(load_description(robot).drones)
            for pattern, (msgtype, _) in INTERFACE_PATTERNS.items():
                if pattern.startswith("/fpr/drone*/"):
                    for k in range(1, n_drones + 1):
                        self._early[pattern.replace("drone*", f"drone{k}", 1)] = msgtype
        # topic -> (subscription, qos, qos decided from seen publishers)
        self._subs: dict[str, tuple[Any, TopicQos, bool]] = {}
        self._failed: set[str] = set()
        self._poll()
        # on the wall clock: with use_sim_time a simulated-time timer first fired ~2.9 s after
        # the relays were active (the sim's clock runs slower), and the bags missed their first
        # DroneStatus; the messages' receive times stay on the node's (simulated) clock
        self._timer = self.create_timer(
            float(self.get_parameter("discovery_period_s").value),
            self._poll,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )

    # -- discovery ---------------------------------------------------------------------------
    def _offered(self, topic: str) -> list[TopicQos]:
        return [
            from_profile(i.qos_profile)
            for i in self.get_publishers_info_by_topic(topic)
            if i.node_name != self.get_name()
        ]

    def _poll(self) -> None:
        discovered = {n: list(t) for n, t in self.get_topic_names_and_types()}
        for name, msgtype in self._early.items():
            if name not in discovered:
                discovered[name] = [msgtype]
        for topic, msgtype in select_topics(
            discovered, self._topics, self._all, self._exclude
        ).items():
            if topic in self._failed:
                continue
            offered = self._offered(topic)
            have = self._subs.get(topic)
            if have is not None and (have[2] or not offered):
                continue
            contract = contract_for(topic)
            qos = recording_qos(contract[1] if contract else None, offered, self._depth)
            if have is not None:
                if have[1] == qos:
                    self._subs[topic] = (have[0], qos, True)
                    continue
                # first publishers offer something the early subscription would not match
                self.destroy_subscription(have[0])
                self.get_logger().info(f"{topic}: resubscribing with {qos}")
            self._subscribe(topic, msgtype, qos, bool(offered))

    def _subscribe(self, topic: str, msgtype: str, qos: TopicQos, decided: bool) -> None:
        try:
            cls = message_class(msgtype)
            self.writer.add_topic(topic, msgtype, qos)
        except (ImportError, BagError) as exc:
            self._failed.add(topic)
            self.get_logger().error(f"not recording {topic}: {exc}")
            return
        sub = self.create_subscription(
            cls,
            topic,
            lambda data, t=topic: self._on_message(t, data),
            to_profile(qos),
            raw=True,
            # no QoS event handlers: rclpy's default two per subscription (incompatible QoS and
            # type warnings) are waitables the executor walks on every wake-up, ~60 for the
            # graph's topics; the QoS here is chosen from what the publishers offer
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False),
        )
        self._subs[topic] = (sub, qos, decided)
        self.get_logger().info(f"recording {topic} [{msgtype}] {qos.reliability}")

    def _on_message(self, topic: str, data: bytes) -> None:
        if not self.writer.closed:
            self.writer.write(topic, self.get_clock().now().nanoseconds, data)

    @property
    def recorded_topics(self) -> list[str]:
        return sorted(self._subs)

    def running(self) -> bool:
        """False once duration_s has passed since the first call (as the node starts spinning:
        fpr_common.node_main.run_node)."""
        if self._end_s is None:
            self._end_s = time.monotonic() + self.duration_s if self.duration_s > 0 else math.inf
        return time.monotonic() < self._end_s

    def close(self) -> None:
        """Close the bag (idempotent) and log what was recorded."""
        if not self.writer.closed:
            self.writer.close()
            counts = self.writer.message_counts
            self.get_logger().info(
                f"closed {self.writer.path}: {sum(counts.values())} messages "
                + ", ".join(f"{t} {n}" for t, n in sorted(counts.items()))
            )


def create_node(**node_kwargs: Any) -> RecorderNode:
    """For fpr_container (fpr_bringup.container): the node, built with its own arguments."""
    return RecorderNode(**node_kwargs)


def main(args: list[str] | None = None) -> int:
    # run_node's EventsExecutor runs callbacks in arrival order, so a message's receive time on
    # sim time is the last /clock that arrived before it
    rows = params.from_table(PARAMETERS)
    refused = (ValueError, ParameterException)  # a bad parameter, named
    return run_node(
        "fpr_record", RecorderNode, args, __doc__, rows, refused=refused, timeout_s=0.05
    )


if __name__ == "__main__":
    sys.exit(main())
