"""Lifecycle requests in the wrong state are answered with an error, never a crash (issue 30):
every lifecycle node of the stack gets `activate` / `deactivate` / `cleanup` over its
change_state service while unconfigured (after a failed configure, for the relay), answers
success false, stays unconfigured and keeps serving; a valid request then still succeeds."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from fpr_common.lifecycle import transition_allowed
from fpr_controller.controller_node import ControllerNode
from fpr_mavlink_bridge.fake_px4 import FakePx4
from fpr_mavlink_bridge.relay_node import RelayNode

CURVE = str(Path(__file__).resolve().parents[1] / "config" / "params" / "thrust_curve.yaml")


def test_transition_allowed_by_label_or_id():
    available = [(1, "configure", 1, "unconfigured", 10, "configuring")]
    assert transition_allowed(available, 1, "")
    assert transition_allowed(available, 0, "configure")
    assert not transition_allowed(available, Transition.TRANSITION_ACTIVATE, "")
    assert not transition_allowed(available, 1, "activate")  # the label wins over the id


def _call(ex, client, request, timeout_s=10.0):
    assert client.wait_for_service(timeout_sec=timeout_s), f"{client.srv_name} not offered"
    future = client.call_async(request)
    end = time.monotonic() + timeout_s
    while not future.done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert future.done(), f"{client.srv_name}: no answer within {timeout_s} s"
    return future.result()


def _change(ex, node, peer, transition_id=0, label=""):
    req = ChangeState.Request()
    req.transition.id, req.transition.label = transition_id, label
    client = peer.create_client(ChangeState, f"/{node.get_name()}/change_state")
    try:
        return _call(ex, client, req).success
    finally:
        peer.destroy_client(client)


def _state(ex, node, peer):
    client = peer.create_client(GetState, f"/{node.get_name()}/get_state")
    try:
        return _call(ex, client, GetState.Request()).current_state.label
    finally:
        peer.destroy_client(client)


WRONG_WHILE_UNCONFIGURED = [
    (Transition.TRANSITION_ACTIVATE, ""),
    (Transition.TRANSITION_DEACTIVATE, ""),
    (Transition.TRANSITION_CLEANUP, ""),
    (0, "activate"),
]


@pytest.mark.parametrize("which", ["relay", "controller"])
def test_wrong_state_requests_are_refused_and_the_node_serves_on(which):
    rclpy.init()
    fake = FakePx4().__enter__()
    try:
        if which == "relay":
            # a configure that fails first (the case of issue 30: then an activate came)
            node = RelayNode(
                "lifecycle_check_relay",
                parameter_overrides=[
                    Parameter("connection", value="/dev/nonexistent_fpr_tty:921600"),
                    Parameter("thrust_curve_file", value=CURVE),
                ],
            )
        else:
            node = ControllerNode(
                "lifecycle_check_controller",
                parameter_overrides=[Parameter("trigger", value="state")],
            )
        peer = rclpy.create_node(f"lifecycle_check_peer_{which}")
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        ex.add_node(peer)
        if which == "relay":
            assert not _change(ex, node, peer, Transition.TRANSITION_CONFIGURE)
            assert "cannot open" in node.last_error
        for transition_id, label in WRONG_WHILE_UNCONFIGURED:
            assert not _change(ex, node, peer, transition_id, label), (transition_id, label)
            assert _state(ex, node, peer) == "unconfigured"
        if which == "relay":
            node.set_parameters([Parameter("connection", value=f"udpout:{fake.address}")])
        assert _change(ex, node, peer, Transition.TRANSITION_CONFIGURE)
        assert _state(ex, node, peer) == "inactive"
        assert not _change(ex, node, peer, Transition.TRANSITION_CONFIGURE)  # already inactive
        assert not _change(ex, node, peer, Transition.TRANSITION_DEACTIVATE)
        assert _change(ex, node, peer, Transition.TRANSITION_ACTIVATE)
        assert _state(ex, node, peer) == "active"
        assert _change(ex, node, peer, Transition.TRANSITION_DEACTIVATE)
        assert _change(ex, node, peer, Transition.TRANSITION_CLEANUP)
        ex.remove_node(node)
        node._teardown()
        node.destroy_node()
        peer.destroy_node()
    finally:
        fake.__exit__(None, None, None)
        rclpy.try_shutdown()
