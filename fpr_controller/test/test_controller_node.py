"""In-process test of the controller node: State in -> one DroneCommand per drone out (stamped
with the state's stamp), diagnostics, start service, NaN state rejected, bad parameters refused."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from fpr_common.qos import COMMAND_QOS, LOG_QOS, STATE_QOS
from fpr_common.stamp_window import stamp_s as _stamp_s
from fpr_controller.controller_node import ControllerNode
from fpr_model.description import load_description
from fpr_model.model import FprModel
from fpr_model.trajectory import load_trajectory
from fpr_msgs.msg import ControllerDiagnostics, DroneCommand, State

#: these states are stamped 5-7 s on the wall clock; the stamp window has its own tests
NO_STAMP_CHECK = Parameter("stamp_window_s", value=1e10)


def _spin_until(ex, pred, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
        if pred():
            return True
    return False


def _state_msg(q, v, sec, nanosec=0):
    m = State()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.header.frame_id = "world"
    p, o = m.platform.position, m.platform.orientation
    p.x, p.y, p.z = (float(x) for x in q[0:3])
    o.x, o.y, o.z, o.w = (float(x) for x in q[3:7])
    m.joint_positions = [float(x) for x in q[7:]]
    m.joint_velocities = [float(x) for x in v[6:]]
    return m


def _active_with_peer(ctx, node, peer_name: str):
    """`node` configured and activated, a peer node listening to its three drones' commands and
    to /diagnostics with a /fpr/state publisher and a start_trajectory client, one executor for
    both, all matched: (peer, executor, commands by drone 1-3, arrays, publisher, client). The
    caller shuts the executor down and destroys both nodes."""
    peer = rclpy.create_node(peer_name, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(peer)
    assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS, node.last_error
    assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    cmds: dict[int, list[DroneCommand]] = {1: [], 2: [], 3: []}
    arrays: list[DiagnosticArray] = []
    for k in cmds:
        peer.create_subscription(
            DroneCommand, f"/fpr/drone{k}/command", cmds[k].append, COMMAND_QOS
        )
    peer.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, LOG_QOS)
    pub = peer.create_publisher(State, "/fpr/state", STATE_QOS)
    start = peer.create_client(Trigger, "/fpr_controller/start_trajectory")
    assert _spin_until(
        ex,
        lambda: (
            pub.get_subscription_count() > 0
            and all(peer.count_publishers(f"/fpr/drone{k}/command") for k in cmds)
            and start.service_is_ready()
        ),
    )
    return peer, ex, cmds, arrays, pub, start


def test_node_state_in_commands_out(ctx):
    node = ControllerNode(
        context=ctx, parameter_overrides=[Parameter("trigger", value="state"), NO_STAMP_CHECK]
    )
    peer, ex, cmds, arrays, pub, start = _active_with_peer(ctx, node, "fpr_controller_test_peer")
    try:
        diags: list[ControllerDiagnostics] = []
        peer.create_subscription(
            ControllerDiagnostics, "/fpr/controller/diagnostics", diags.append, LOG_QOS
        )
        model = FprModel(load_description("3dsr"))
        q0 = load_trajectory("table2", model.joint_names).sample(0.0).q
        v0 = np.zeros(model.n_q)

        def got(sec):
            return lambda: (
                all(any(c.header.stamp.sec == sec for c in cmds[k]) for k in cmds)
                and any(d.header.stamp.sec == sec for d in diags)
            )

        # IDLE: minimum thrust, stamped with the state's stamp
        pub.publish(_state_msg(q0, v0, 5, 123))
        assert _spin_until(ex, got(5))
        for k in cmds:
            c = [c for c in cmds[k] if c.header.stamp.sec == 5][-1]
            assert c.header.stamp.nanosec == 123
            assert c.drone_index == k - 1 and c.drone_name == f"drone{k}"
            assert c.mode == DroneCommand.MODE_IDLE
            assert c.thrust_n == pytest.approx(model.min_thrust_n[k - 1])
            h = np.array([c.attitude.x, c.attitude.y, c.attitude.z, c.attitude.w])
            assert abs(np.linalg.norm(h) - 1.0) < 1e-9
        assert diags[-1].state == ControllerDiagnostics.STATE_IDLE
        assert _spin_until(ex, lambda: len(arrays) > 0)

        # start: tracking, hover share of the weight at the first waypoint
        assert _spin_until(ex, lambda: start.service_is_ready())
        fut = start.call_async(Trigger.Request())
        assert _spin_until(ex, fut.done)
        assert fut.result().success, fut.result().message
        pub.publish(_state_msg(q0, v0, 6))
        assert _spin_until(ex, got(6))
        thrusts = [[c for c in cmds[k] if c.header.stamp.sec == 6][-1].thrust_n for k in cmds]
        hover = np.linalg.norm(model.hover_forces(q0).reshape(3, 3), axis=1)
        np.testing.assert_allclose(thrusts, hover, rtol=0.05)
        d6 = [d for d in diags if d.header.stamp.sec == 6][-1]
        assert d6.state == ControllerDiagnostics.STATE_TRACKING
        assert len(d6.error) == 9 and len(d6.alpha_f) == 9 and len(d6.thrust_saturated) == 3
        assert 5.0 < d6.cond_j < 8.0

        # NaN state: rejected with a diagnostic, the drones get finite commands
        bad = q0.copy()
        bad[1] = math.nan
        pub.publish(_state_msg(bad, v0, 7))
        assert _spin_until(ex, got(7))
        d7 = [d for d in diags if d.header.stamp.sec == 7][-1]
        assert "rejected" in d7.message and "NaN" in d7.message
        for k in cmds:
            c = [c for c in cmds[k] if c.header.stamp.sec == 7][-1]
            assert math.isfinite(c.thrust_n) and math.isfinite(c.attitude.w)
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()


@pytest.mark.parametrize(
    "override, match",
    [
        (Parameter("ki_position", value=[40.0]), "ki[0]"),
        (Parameter("trigger", value="sometimes"), "parameter trigger"),
        (Parameter("rate_hz", value=0.0), "rate_hz"),
        (Parameter("trajectory", value="no_such_trajectory"), "parameter trajectory"),
    ],
)
def test_bad_parameters_are_refused_at_configure(ctx, override, match):
    node = ControllerNode(context=ctx, parameter_overrides=[override])
    try:
        assert node.trigger_configure() != TransitionCallbackReturn.SUCCESS
        assert match in node.last_error
    finally:
        node.destroy_node()


def test_start_time_s_schedules_the_trajectory_clock(ctx):
    """start_time_s later than now: the start is accepted and the clock runs from then."""
    node = ControllerNode(
        context=ctx,
        parameter_overrides=[
            Parameter("trigger", value="state"),
            Parameter("start_time_s", value=4.0e9),  # wall clock here: 2096
        ],
    )
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS, node.last_error
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        res = node._on_start(Trigger.Request(), Trigger.Response())
        assert res.success and "starts at t = 4000000000.000 s" in res.message
        assert node.controller.trajectory_time(4.0e9 + 2.0) == pytest.approx(2.0)
    finally:
        node.destroy_node()


def test_a_negative_start_time_s_fails_configure_naming_it(ctx):
    node = ControllerNode(context=ctx, parameter_overrides=[Parameter("start_time_s", value=-1.0)])
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert "start_time_s" in node.last_error
    finally:
        node.destroy_node()


def test_a_refused_start_then_an_accepted_one_both_answer(ctx):
    """start_trajectory before activation (refused, logged as a warning) and after (accepted,
    logged as info): rclpy refuses two severities from one call site, which once killed the
    controller in a flight whose director retried the start."""
    node = ControllerNode(context=ctx, parameter_overrides=[Parameter("trigger", value="state")])
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS, node.last_error
        refused = node._on_start(Trigger.Request(), Trigger.Response())
        assert not refused.success and "not active" in refused.message
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        accepted = node._on_start(Trigger.Request(), Trigger.Response())
        assert accepted.success, accepted.message
    finally:
        node.destroy_node()


def test_the_robots_own_joint_gains_reach_the_law(ctx):
    # 6dus.yaml's controller block (K_p 35 on its joints) over the groups (here the node's
    # defaults, the paper's 7: no parameter file in-process)
    node = ControllerNode(
        context=ctx,
        parameter_overrides=[
            Parameter("robot", value="6dus"),
            Parameter("trajectory", value="generic_short"),
        ],
    )
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS, node.last_error
        kp = node.controller.config.gains.kp
        np.testing.assert_array_equal(kp[6:], 35.0)
        np.testing.assert_array_equal(kp[:6], 7.0)
    finally:
        node.destroy_node()


def _stamped(q, v, t_s):
    return _state_msg(q, v, int(t_s // 1), int(round((t_s % 1.0) * 1e9)) % 10**9)


def test_queued_states_are_judged_on_their_stamps_and_only_the_newest_converted(ctx, monkeypatch):
    """A batch of queued states (the one the callback got and those take_queued finds): every
    stamp is judged in order, the newest that passes is the only one converted and the one the
    step answers; a stamp-rejected one is counted and said; when the newest's content is
    refused, the one before it is converted (the state the old conversion of every state
    left cached)."""
    import fpr_controller.controller_node as controller_node

    # a window wide enough for a loaded machine's delays, far narrower than the bad stamps
    window = Parameter("stamp_window_s", value=30.0)
    node = ControllerNode(
        context=ctx, parameter_overrides=[Parameter("trigger", value="state"), window]
    )
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS, node.last_error
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        model = node.model
        q0 = load_trajectory("table2", model.joint_names).sample(0.0).q
        v0 = np.zeros(model.n_q)
        converted, cached, outs, answered = [], [], [], []
        take, set_state, step = node._take_state, node.controller.set_state, node.controller.step
        monkeypatch.setattr(node, "_take_state", lambda m, now: converted.append(m) or take(m, now))

        def record_set_state(*args, **kw):
            refused = set_state(*args, **kw)
            cached.append((kw["stamp_s"], refused))
            return refused

        monkeypatch.setattr(node.controller, "set_state", record_set_state)
        monkeypatch.setattr(node.controller, "step", lambda now: outs.append(step(now)) or outs[-1])
        publish = node._compute_and_publish
        monkeypatch.setattr(
            node, "_compute_and_publish", lambda now, st: answered.append(st) or publish(now, st)
        )

        def batch(*msgs):
            monkeypatch.setattr(controller_node, "take_queued", lambda sub: list(msgs[1:]))
            node._on_state(msgs[0])

        t = node._now()
        m1, m2, m3 = (_stamped(q0, v0, t - dt) for dt in (0.03, 0.02, 0.01))
        future = _stamped(q0, v0, t + 1000.0)
        batch(m1, future, m2, m3)
        assert converted == [m3]
        assert cached == [(pytest.approx(t - 0.01, abs=1e-6), None)]
        assert answered == [m3.header.stamp]
        assert node.stamp_window.counts["stamp_from_future"] == 1
        assert node.stamp_window.accepted == 3
        assert "stamp_from_future" in outs[-1].message

        # the newest's content refused (NaN): the one before it is cached, the step answers
        # the newest stamp that passed, and both refusals are said
        bad = q0.copy()
        bad[1] = math.nan
        converted.clear()
        cached.clear()
        t = node._now()
        m4, m5 = _stamped(q0, v0, t - 0.02), _stamped(bad, v0, t - 0.01)
        batch(m4, _stamped(q0, v0, t - 100.0), m5)
        assert converted == [m5, m4]
        assert [refused is None for _, refused in cached] == [False, True]
        assert cached[1][0] == pytest.approx(t - 0.02, abs=1e-6)
        assert answered[-1] == m5.header.stamp
        assert node.stamp_window.counts["stamp_too_old"] == 1
        assert "stamp_too_old" in outs[-1].message and "NaN" in outs[-1].message

        # every stamp rejected: nothing converted, no step
        converted.clear()
        n_steps = len(outs)
        batch(_stamped(q0, v0, node._now() + 50.0))
        assert converted == [] and len(outs) == n_steps
    finally:
        node.destroy_node()


def test_each_step_publishes_its_own_values_in_each_drones_command(ctx, monkeypatch):
    """The command messages are built once and refilled every step: what a step publishes
    (serialized at the publish call, as rclpy copies it) carries that step's stamp, thrust,
    attitude and mode, and each drone's index and name, never another step's or drone's."""
    from rclpy.serialization import deserialize_message, serialize_message

    node = ControllerNode(
        context=ctx,
        parameter_overrides=[
            Parameter("trigger", value="state"),
            Parameter("idle_output", value="hover"),
        ],
    )
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS, node.last_error
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        sent: list[tuple[int, DroneCommand]] = []
        for k, pub in enumerate(node._cmd_pubs):
            monkeypatch.setattr(
                pub,
                "publish",
                lambda m, k=k: sent.append(
                    (k, deserialize_message(serialize_message(m), DroneCommand))
                ),
            )
        outs = []
        step = node.controller.step
        monkeypatch.setattr(node.controller, "step", lambda now: outs.append(step(now)) or outs[-1])
        model = node.model
        q0 = load_trajectory("table2", model.joint_names).sample(0.0).q
        v0 = np.zeros(model.n_q)
        tilted = q0.copy()
        tilted[3:7] = (0.0, math.sin(0.1), 0.0, math.cos(0.1))  # 11.5 deg about y
        t = node._now()
        node._on_state(_stamped(q0, v0, t - 0.02))
        assert node.controller.start(node._now())[0]
        node._on_state(_stamped(tilted, v0, t - 0.01))
        assert len(sent) == 6 and len(outs) == 2
        for i, out in enumerate(outs):
            for k in range(3):
                kk, c = sent[3 * i + k]
                assert kk == k and c.drone_index == k and c.drone_name == f"drone{k + 1}"
                assert c.header.frame_id == "world"
                assert _stamp_s(c.header.stamp) == pytest.approx(t - 0.02 + 0.01 * i, abs=1e-6)
                assert c.mode == out.mode
                assert c.thrust_n == out.thrust_n[k]
                h = [c.attitude.x, c.attitude.y, c.attitude.z, c.attitude.w]
                assert h == out.attitude_xyzw[k].tolist()
        # the two steps' commands differ (hover, then tracking a tilted platform)
        assert sent[0][1].mode != sent[3][1].mode
        assert [c.thrust_n for _, c in sent[:3]] != [c.thrust_n for _, c in sent[3:]]
    finally:
        node.destroy_node()
