"""Each package defines the QoS of the topics it publishes or subscribes in its own `qos` module
(the relay runs on an onboard computer with fpr_msgs only, so there is no shared Python package to
hold one copy). This test holds every copy to the one contract, docs/interfaces.md as
`fpr_bringup.bag` encodes it: a publisher and a subscriber that disagree on reliability or
durability do not match, and the link is silently dead."""

from __future__ import annotations

import importlib

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from fpr_bringup.bag import contract_for

# (module, profile name) -> the topics of the contract it is used on
USES = {
    ("fpr_controller.qos", "STATE_QOS"): ["/fpr/state"],
    ("fpr_controller.qos", "COMMAND_QOS"): ["/fpr/drone1/command"],
    ("fpr_controller.qos", "LOG_QOS"): [
        "/fpr/reference",
        "/fpr/controller/diagnostics",
        "/diagnostics",
    ],
    ("fpr_mavlink_bridge.qos", "COMMAND_QOS"): ["/fpr/drone1/command"],
    ("fpr_mavlink_bridge.qos", "STATUS_QOS"): ["/fpr/drone1/status"],
    ("fpr_mavlink_bridge.qos", "DIAGNOSTICS_QOS"): ["/diagnostics"],
    ("fpr_sim.qos", "CLOCK_QOS"): ["/clock"],
    ("fpr_sim.qos", "SENSOR_QOS"): ["/mocap/platform/pose", "/mocap/frame"],
    ("fpr_sim.qos", "TRUTH_QOS"): ["/fpr/ground_truth/state"],
    ("fpr_sim.qos", "COMMAND_QOS"): ["/fpr/drone1/command"],
    ("fpr_estimator.qos", "SENSOR"): ["/fpr/mocap/configuration", "/mocap/frame"],
    ("fpr_estimator.qos", "STATE"): ["/fpr/state"],
    ("fpr_estimator.qos", "COMMAND"): ["/fpr/drone1/command"],
    ("fpr_estimator.qos", "DIAGNOSTICS"): ["/diagnostics"],
    ("fpr_viz.viz_node", "TF_QOS"): ["/tf"],
    ("fpr_viz.viz_node", "TF_STATIC_QOS"): ["/tf_static"],
    ("fpr_viz.viz_node", "MARKERS_QOS"): ["/fpr/viz/markers"],
}

#: where "keep last 1" is the point (only the newest state, set-point or clock counts), the depth
#: is part of the contract too; elsewhere it is each endpoint's own queue
DEPTH_MATTERS = {"/fpr/state", "/fpr/drone1/command", "/clock"}


def _profile(module: str, name: str) -> QoSProfile:
    return getattr(importlib.import_module(module), name)


@pytest.mark.parametrize(("module", "name"), sorted(USES))
def test_each_packages_qos_profile_matches_the_interface_contract(module, name):
    prof = _profile(module, name)
    for topic in USES[(module, name)]:
        contract = contract_for(topic)
        assert contract is not None, f"{topic} is not in docs/interfaces.md's contract"
        want = contract[1]
        where = f"{module}.{name} on {topic}"
        rel = "reliable" if prof.reliability == ReliabilityPolicy.RELIABLE else "best_effort"
        assert rel == want.reliability, f"{where}: {rel}, contract {want.reliability}"
        dur = (
            "transient_local" if prof.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
        )
        assert dur == want.durability, f"{where}: {dur}, contract {want.durability}"
        assert prof.history == HistoryPolicy.KEEP_LAST, f"{where}: history {prof.history}"
        if topic in DEPTH_MATTERS:
            assert prof.depth == want.depth, f"{where}: depth {prof.depth}, contract {want.depth}"


def test_every_copy_of_one_topics_profile_is_the_same():
    """The command QoS is defined by the controller, the relay, the simulator (direct mode) and
    the estimator (its prediction input): all four the same profile."""
    by_topic: dict[str, set[tuple]] = {}
    for (module, name), topics in USES.items():
        p = _profile(module, name)
        for t in topics:
            by_topic.setdefault(t, set()).add((p.reliability, p.durability, p.history))
    for topic, kinds in by_topic.items():
        assert len(kinds) == 1, f"{topic}: {len(kinds)} different profiles {kinds}"
    assert len([k for k, ts in USES.items() if "/fpr/drone1/command" in ts]) == 4
