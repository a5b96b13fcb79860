"""The sim node in a ROS graph: lockstep through topics is deterministic; parameters validated."""

import os
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from fpr_common.qos import CLOCK_QOS, COMMAND_QOS, SENSOR_QOS, TRUTH_QOS
from fpr_model.description import load_description
from fpr_msgs.msg import DroneCommand, MocapFrame, State
from fpr_sim.core import Simulator, hover_commands, load_sim_config
from fpr_sim.realism import load_realism
from fpr_sim.sim_node import SimNode
from tests.helpers.slot import run_slot


def _pose_tuple(pose) -> tuple[float, ...]:
    p, o = pose.position, pose.orientation
    return (p.x, p.y, p.z, o.x, o.y, o.z, o.w)


def _stamp_ms(stamp) -> int:
    return round((stamp.sec + stamp.nanosec * 1e-9) * 1000)


def _run_graph(
    seed: int, sim_duration_s: float, profile: str = "paper", mocap_output: str = "pose_topics"
):
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        sim = SimNode(
            context=ctx,
            parameter_overrides=[
                Parameter("realism_profile", value=profile),
                Parameter("seed", value=seed),
                Parameter("clock_mode", value="lockstep"),
                Parameter("mocap_output", value=mocap_output),
            ],
        )
        pilot = Node("pilot", context=ctx)
        n = sim.sim.n
        cmds = hover_commands(sim.sim.fpr, sim.sim.fpr.nominal_configuration())
        pubs = [
            pilot.create_publisher(DroneCommand, f"/fpr/drone{k + 1}/command", COMMAND_QOS)
            for k in range(n)
        ]
        clocks, truth, mocap = [], {}, []

        def on_clock(msg):
            clocks.append(msg.clock.sec + msg.clock.nanosec * 1e-9)
            for k, (thrust, att) in enumerate(cmds):
                c = DroneCommand()
                c.header.stamp = msg.clock
                c.drone_index = k
                c.thrust_n = thrust
                c.attitude.x, c.attitude.y, c.attitude.z, c.attitude.w = map(float, att)
                pubs[k].publish(c)

        def on_truth(msg):
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            p = msg.platform.position
            truth[round(t * 1000)] = (p.x, p.y, p.z, *msg.joint_positions)

        pilot.create_subscription(Clock, "/clock", on_clock, CLOCK_QOS)
        pilot.create_subscription(State, "/fpr/ground_truth/state", on_truth, TRUTH_QOS)
        # mocap: (stamp [ms], body, pose) of every body, from either output
        for b in sim.sim.mocap_body_names:
            pilot.create_subscription(
                PoseStamped,
                f"/mocap/{b}/pose",
                lambda m, b=b: mocap.append((_stamp_ms(m.header.stamp), b, _pose_tuple(m.pose))),
                SENSOR_QOS,
            )

        def on_frame(m: MocapFrame) -> None:
            assert len(m.body_names) == len(m.poses)
            for b, pose in zip(m.body_names, m.poses, strict=True):
                mocap.append((_stamp_ms(m.header.stamp), b, _pose_tuple(pose)))

        pilot.create_subscription(MocapFrame, "/mocap/frame", on_frame, SENSOR_QOS)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(sim)
        ex.add_node(pilot)
        end = time.monotonic() + 60.0
        while sim.sim.time_s < sim_duration_s - 1e-9 and time.monotonic() < end:
            for _ in range(8):  # let every subscriber's callbacks run, not only the sim's
                ex.spin_once(timeout_sec=0.0)
            if not sim.tick():
                ex.spin_once(timeout_sec=0.001)
        for _ in range(50):  # drain what is in flight
            ex.spin_once(timeout_sec=0.002)
        t_end = sim.sim.time_s
        final = sim.sim.configuration()
        sim.destroy_node()
        pilot.destroy_node()
        return t_end, final, truth, clocks, mocap
    finally:
        rclpy.shutdown(context=ctx)


def test_lockstep_through_topics_is_deterministic():
    a = _run_graph(5, 0.5)
    b = _run_graph(5, 0.5)
    assert a[0] == pytest.approx(0.5) and b[0] == pytest.approx(0.5)
    np.testing.assert_array_equal(a[1], b[1])  # identical trajectories, bit for bit
    common = sorted(set(a[2]) & set(b[2]))
    assert len(common) >= 40
    for k in common:
        assert a[2][k] == b[2][k]
    # /clock advanced in control periods
    steps = np.diff(sorted(set(a[3])))
    np.testing.assert_allclose(steps, 0.005, atol=1e-9)
    platform = [m for m in a[4] if m[1] == "platform"]
    assert len(platform) > 50  # MOCAP samples published (paper profile: noisy, 1 % dropped)
    c = _run_graph(6, 0.5)
    assert np.abs(c[1] - a[1]).max() > 1e-6  # another seed, another run


def test_bad_parameter_is_rejected_with_its_name():
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        with pytest.raises(Exception, match="clock_mode"):
            SimNode(context=ctx, parameter_overrides=[Parameter("clock_mode", value="warp")])
        with pytest.raises(Exception, match="initial_configuration"):
            SimNode(
                context=ctx,
                parameter_overrides=[Parameter("initial_configuration", value=[0.0, 1.0])],
            )
        with pytest.raises(Exception, match="mocap_output"):
            SimNode(context=ctx, parameter_overrides=[Parameter("mocap_output", value="vrpn")])
        with pytest.raises(Exception, match="lockstep_command_delay_periods"):
            SimNode(
                context=ctx,
                parameter_overrides=[Parameter("lockstep_command_delay_periods", value=1)],
            )
    finally:
        rclpy.shutdown(context=ctx)


def _command(stamp_s: float, thrust_n: float, w: float = 1.0) -> DroneCommand:
    c = DroneCommand()
    c.header.stamp.sec = int(stamp_s)
    c.header.stamp.nanosec = round((stamp_s - int(stamp_s)) * 1e9)
    c.thrust_n, c.attitude.w = thrust_n, w
    return c


def test_direct_commands_queued_are_judged_and_a_strangers_copy_does_not_displace():
    """Direct mode, lockstep: drone 1's queue holds the graph's command (newest stamp) and,
    received after it, a stranger's copy 1 s old; the graph's acts (a keep-last-1 reader
    applied the stranger's). One stamped beyond the window is refused and counted; a newest
    one with a non-unit quaternion is refused and the next newest valid one acts."""
    from fpr_common.qos import READER_DEPTH

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        sim = SimNode(context=ctx, parameter_overrides=[Parameter("clock_mode", value="lockstep")])
        subs = [s for s in sim.subscriptions if s.topic_name == "/fpr/drone1/command"]
        assert len(subs) == 1 and subs[0].qos_profile.depth == READER_DEPTH
        px4 = sim.sim.px4[0]
        t = sim.sim.time_s
        thrust = sim.sim.cfg.thrust_curve.normalized_from_newtons
        sim.pending[0] += [_command(t, 6.0), _command(t - 1.0, 30.0)]
        sim._apply_inputs()
        assert px4.last_setpoint.thrust_normalized == pytest.approx(thrust(6.0)[0])
        assert sim.rejected == 0 and sim.pending[0] == []
        sim.pending[0] += [_command(t, 7.0), _command(t + 5.0, 0.0)]
        sim._apply_inputs()
        assert px4.last_setpoint.thrust_normalized == pytest.approx(thrust(7.0)[0])
        assert sim.rejected == 1 and sim.gate.future_rejected == 1
        sim.pending[0] += [_command(t, 8.0), _command(t, 9.0, w=2.0)]
        sim._apply_inputs()
        assert px4.last_setpoint.thrust_normalized == pytest.approx(thrust(8.0)[0])
        assert sim.rejected == 2
        sim.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_pipelined_lockstep_publishes_a_period_only_once_the_last_frame_is_answered():
    """lockstep_command_delay_periods 1: the sim steps the next period at once, but holds its
    /clock (and its frame) back until every drone has answered the period published last, so the
    graph's clocks cannot move on while it computes that answer; each answer acts one period
    after its stamp."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    ctx = Context()
    rclpy.init(context=ctx)
    base_port = 24000 + run_slot() * 3
    node = SimNode(
        context=ctx,
        parameter_overrides=[
            Parameter("clock_mode", value="lockstep"),
            Parameter("lockstep_gate", value="clock"),
            Parameter("lockstep_command_delay_periods", value=1),
            Parameter("command_source", value="mavlink"),
            Parameter("mavlink_base_port", value=base_port),
        ],
    )
    n = node.sim.n
    clients = [
        mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{base_port + k}", source_system=k + 1, source_component=191
        )
        for k in range(n)
    ]
    published: list[float] = []
    publish = node.clock_pub.publish

    def record(msg):
        published.append(round(msg.clock.sec + msg.clock.nanosec * 1e-9, 6))
        publish(msg)

    node.clock_pub.publish = record
    level_ned_frd_wxyz = [1.0, 0.0, 0.0, 0.0]

    def answer(stamp_ms: int, thrust: float) -> None:
        for k, c in enumerate(clients):
            c.mav.set_attitude_target_send(
                stamp_ms, k + 1, 1, 0, level_ned_frd_wxyz, 0.0, 0.0, 0.0, thrust
            )
        end = time.monotonic() + 5.0
        while time.monotonic() < end and not all(
            abs(ep.last_setpoint_stamp_s - stamp_ms / 1000.0) < 1e-9 for ep in node.endpoints
        ):
            node.tick()
            time.sleep(0.001)

    def settle() -> None:
        for _ in range(20):
            node.tick()
            time.sleep(0.001)

    try:
        answer(0, 0.30)  # engages the gate: period [0, 5 ms) steps, and 5 ms is published
        settle()
        # the answer to t = 0 is in: 5 ms went out and [5, 10 ms) is stepped, but 10 ms waits
        # for the answer to 5 ms however long the graph takes
        assert node.sim.time_s == pytest.approx(0.010)
        assert max(published) == pytest.approx(0.005), published
        # the set-point stamped 0 acts in [5, 10 ms), one period after its stamp
        assert all(px.last_setpoint.thrust_normalized == pytest.approx(0.30) for px in node.sim.px4)
        answer(5, 0.35)
        settle()
        assert max(published) == pytest.approx(0.010), published
        assert node.sim.time_s == pytest.approx(0.015)
        assert all(px.last_setpoint.thrust_normalized == pytest.approx(0.35) for px in node.sim.px4)
    finally:
        for c in clients:
            c.close()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_graph_run_equals_the_headless_run():
    t_end, q, *_ = _run_graph(3, 0.5, profile="paper")
    assert t_end == pytest.approx(0.5)
    # the same commands through the headless API, one per drone per period from t = 0
    sim = Simulator(load_description("3dsr"), load_sim_config(), load_realism("paper"), seed=3)
    cmds = hover_commands(sim.fpr, sim.fpr.nominal_configuration())
    while sim.time_s < 0.5 - 1e-9:
        for k, (thrust, att) in enumerate(cmds):
            sim.set_command(k, thrust, att)
        sim.step_control_period()
    np.testing.assert_array_equal(q, sim.configuration())
    assert np.all(np.isfinite(q))


def test_mocap_frame_output_carries_the_same_poses_as_the_pose_topics():
    """mocap_output frame: one MocapFrame per exposure time with every body of that frame, the
    same poses (noise, drops and latency included) as the per-body PoseStamped topics."""
    *_, per_body = _run_graph(7, 0.3, mocap_output="pose_topics")
    *_, framed = _run_graph(7, 0.3, mocap_output="frame")
    assert len(per_body) > 6 * 40
    # the pose topics are best effort: compare what both received (on one host: nearly all)
    a = {(t, b): pose for t, b, pose in per_body}
    b = {(t, body): pose for t, body, pose in framed}
    common = set(a) & set(b)
    assert len(common) >= 0.95 * min(len(a), len(b))
    for key in common:
        assert a[key] == b[key]
    bodies_per_stamp: dict[int, set[str]] = {}
    for t, body, _ in framed:
        bodies_per_stamp.setdefault(t, set()).add(body)
    # paper profile: 1 % of samples dropped, so nearly every frame holds all seven bodies
    full = sum(len(v) == 7 for v in bodies_per_stamp.values())
    assert full >= 0.8 * len(bodies_per_stamp)
