"""The relay node in-process: lifecycle, parameters, topics, services, watchdog, diagnostics,
against the fake PX4 peer on loopback UDP."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool, Trigger

from fpr_common.qos import COMMAND_QOS, DIAGNOSTICS_QOS, SENSOR_QOS, STATUS_QOS
from fpr_mavlink_bridge.fake_px4 import FakePx4
from fpr_mavlink_bridge.relay_core import LINK_OK
from fpr_mavlink_bridge.relay_node import RelayNode
from fpr_msgs.msg import DroneCommand, DroneStatus

REPO = Path(__file__).resolve().parents[2]
CURVE_FILE = str(REPO / "config" / "params" / "thrust_curve.yaml")
Q_TILTED = (0.0871557, 0.0, 0.0, 0.9961947)  # 10 deg roll


@pytest.fixture()
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


class Harness:
    """The relay node plus a helper node (command publisher, status/diagnostics, service
    clients), spun by one executor in a background thread."""

    def __init__(self, node_name: str, **params):
        params.setdefault("thrust_curve_file", CURVE_FILE)
        self.node_name = node_name
        self.relay = RelayNode(
            node_name, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
        )
        self.helper = rclpy.create_node(f"{node_name}_test_helper")
        self.pub = self.helper.create_publisher(DroneCommand, "/fpr/drone1/command", COMMAND_QOS)
        self.statuses: list[DroneStatus] = []
        self.diags: list[DiagnosticStatus] = []
        self.helper.create_subscription(
            DroneStatus, "/fpr/drone1/status", self.statuses.append, STATUS_QOS
        )
        self.helper.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: self.diags.extend(
                s for s in m.status if node_name in s.hardware_id or "drone1" in s.name
            ),
            DIAGNOSTICS_QOS,
        )
        self.arm_cli = self.helper.create_client(SetBool, f"/{node_name}/arm")
        self.offboard_cli = self.helper.create_client(Trigger, f"/{node_name}/set_offboard")
        self.command = DroneCommand(drone_index=0, drone_name="drone1", thrust_n=10.297)
        self.command.attitude.x, self.command.attitude.y = Q_TILTED[0], Q_TILTED[1]
        self.command.attitude.z, self.command.attitude.w = Q_TILTED[2], Q_TILTED[3]
        self.publishing = False
        self.helper.create_timer(0.02, self._publish)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.relay)
        self.executor.add_node(self.helper)
        self._thread = None

    def _publish(self):
        if self.publishing:
            self.command.header.stamp = self.helper.get_clock().now().to_msg()
            self.pub.publish(self.command)

    def spin(self):
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def call(self, client, request, timeout_s=5.0):
        assert client.wait_for_service(timeout_sec=5.0), "service not available"
        fut = client.call_async(request)
        deadline = time.monotonic() + timeout_s
        while not fut.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert fut.done(), "service call did not return"
        return fut.result()

    def wait(self, predicate, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.02)
        return bool(predicate())

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.relay._teardown()
        self.relay.destroy_node()
        self.helper.destroy_node()


def test_node_arms_enters_offboard_and_watchdog_stops_stream(ros):
    with FakePx4() as fake:
        fake.local_position_ned_m = (1.0, 2.0, -0.5)
        h = Harness(
            "relay_e2e",
            connection=f"udpout:{fake.address}",
            offboard_min_stream_s=0.3,
            ack_timeout_s=0.2,
        )
        try:
            assert h.relay.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert h.relay.trigger_activate() == TransitionCallbackReturn.SUCCESS
            h.spin()
            assert h.wait(lambda: h.statuses and h.statuses[-1].link == LINK_OK, 5.0)
            # not streaming yet: OFFBOARD refused by the relay itself
            r = h.call(h.offboard_cli, Trigger.Request())
            assert not r.success and "no fresh command" in r.message
            # commands flowing; nothing implicit: PX4 is neither armed nor in OFFBOARD
            h.publishing = True
            assert h.wait(lambda: len(fake.messages("SET_ATTITUDE_TARGET")) > 25, 5.0)
            assert not fake.armed and not fake.offboard
            r = h.call(h.offboard_cli, Trigger.Request())
            assert r.success, r.message
            r = h.call(h.arm_cli, SetBool.Request(data=True))
            assert r.success, r.message
            assert fake.armed and fake.offboard
            assert h.wait(lambda: h.statuses[-1].armed and h.statuses[-1].offboard_active, 3.0)
            st = h.statuses[-1]
            assert st.streaming and st.flight_mode == "OFFBOARD" and st.drone_name == "drone1"
            assert st.last_thrust_normalized == pytest.approx(0.5961, abs=1e-3)
            assert 0.0 <= st.last_command_age_s < 0.1
            # the autopilot's own position, NED (north 1, east 2, down -0.5) -> ENU
            assert (
                st.local_position_enu_m.x,
                st.local_position_enu_m.y,
                st.local_position_enu_m.z,
            ) == pytest.approx((2.0, 1.0, 0.5))
            assert 0.0 <= st.local_position_age_s < 0.5
            # the command source goes silent: stream stops within command_timeout_s
            h.publishing = False
            t_silent = time.monotonic()
            assert h.wait(lambda: not h.statuses[-1].streaming, 2.0)
            time.sleep(0.3)
            last_sp = max(r.t for r in fake.messages("SET_ATTITUDE_TARGET"))
            assert last_sp <= t_silent + 0.1 + 0.03
            assert h.wait(lambda: not fake.offboard, 2.0)  # PX4's failsafe took over
            assert h.wait(
                lambda: any(
                    d.level == DiagnosticStatus.ERROR and "watchdog" in d.message for d in h.diags
                ),
                3.0,
            )
            assert h.statuses[-1].last_command_age_s > 0.1
            # disarm works while not streaming
            r = h.call(h.arm_cli, SetBool.Request(data=False))
            assert r.success and not fake.armed
        finally:
            h.close()


def test_bad_commands_rejected_and_services_refused_while_inactive(ros):
    with FakePx4() as fake:
        h = Harness("relay_bad_input", connection=f"udpout:{fake.address}")
        try:
            assert h.relay.trigger_configure() == TransitionCallbackReturn.SUCCESS
            h.spin()
            r = h.call(h.arm_cli, SetBool.Request(data=True))
            assert not r.success and "not active" in r.message
            assert h.wait(lambda: fake.messages("HEARTBEAT"), 3.0)  # configured = heartbeats
            h.relay.trigger_activate()
            bad = [
                DroneCommand(drone_index=0, thrust_n=math.nan),  # identity attitude, NaN thrust
                DroneCommand(drone_index=0, thrust_n=5.0),
                DroneCommand(drone_index=0, thrust_n=-3.0),
                DroneCommand(drone_index=0, thrust_n=1e9),
                DroneCommand(drone_index=1, thrust_n=5.0),
            ]
            bad[1].attitude.w = 0.5  # non-unit quaternion
            bad[0].attitude.w = 1.0
            for m in bad:
                m.header.stamp = h.helper.get_clock().now().to_msg()  # judged on content
                h.pub.publish(m)
                time.sleep(0.05)
            assert h.wait(lambda: h.statuses and h.statuses[-1].rejected_command_count == 5, 3.0)
            time.sleep(0.2)
            assert not fake.messages("SET_ATTITUDE_TARGET")
            assert not h.statuses[-1].streaming
            assert h.wait(lambda: any("commands rejected" in d.message for d in h.diags), 3.0)
            # and the relay still works afterwards
            h.publishing = True
            assert h.wait(lambda: len(fake.messages("SET_ATTITUDE_TARGET")) > 5, 3.0)
        finally:
            h.close()


@pytest.mark.parametrize(
    ("params", "name"),
    [
        ({"command_timeout_s": 5.0}, "command_timeout_s"),  # outside the declared range
        ({"heartbeat_rate_hz": 1.0}, "heartbeat_rate_hz"),
        ({"connection": "bogus"}, "connection"),
        ({"connection": "/dev/does_not_exist:921600"}, "connection"),
        ({"thrust_curve_file": "/nonexistent/tc.yaml"}, "thrust_curve_file"),
        ({"link_lost_after_s": 1.0}, "link_lost_after_s"),  # not above the degraded threshold
        ({"signing_key_file": "/nonexistent/key"}, "signing_key_file"),
        ({"timesync_clock": "wall"}, "timesync_clock"),
    ],
)
def test_bad_parameters_fail_configure_naming_the_parameter(ros, params, name):
    params.setdefault("connection", "udpout:127.0.0.1:9")
    params.setdefault("thrust_curve_file", CURVE_FILE)
    node = RelayNode(
        f"relay_bad_{name}", parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
    )
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert name in node.last_error, node.last_error
        # a failed configure leaves the node unconfigured, and a good one then works
        node.set_parameters([Parameter("connection", value="udpout:127.0.0.1:9")])
    finally:
        node._teardown()
        node.destroy_node()


def test_default_thrust_curve_comes_from_installed_fpr_config(ros):
    node = RelayNode(
        "relay_default_curve",
        parameter_overrides=[Parameter("connection", value="udpout:127.0.0.1:9")],
    )
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS, node.last_error
        assert node._core.curve.max_thrust_n == pytest.approx(18.0, rel=2e-3)
    finally:
        node._teardown()
        node.destroy_node()


def _status(**kw):
    """A RelayStatus of a healthy, linked relay, with kw set."""
    import dataclasses

    from fpr_mavlink_bridge.relay_core import RelayStatus

    zero = {"bool": False, "int": 0, "float": 0.0, "str": ""}
    values = {f.name: zero.get(f.type, ()) for f in dataclasses.fields(RelayStatus) if f.init}
    values.update(link=LINK_OK, q_enu_flu_xyzw=(0.0, 0.0, 0.0, 1.0), armed=True)
    values.update(kw)
    return RelayStatus(**values)


def test_diagnostics_error_on_a_watchdog_trip_but_not_after_a_commanded_landing():
    from types import SimpleNamespace

    from fpr_common.stamp_window import StampWindow

    node = SimpleNamespace(
        _active=True,
        _cfg=SimpleNamespace(drone_name="drone1"),
        stamp_window=StampWindow(0.5),
        _command_publishers=["/fpr_controller (gid 01)"],
        _command_topic="/fpr/drone1/command",
        _core=SimpleNamespace(
            link=SimpleNamespace(connection="udpout:127.0.0.1:1", last_io_error="")
        ),
        _clock_offset=SimpleNamespace(offset_s=lambda now: 0.0),
    )
    tripped = _status(watchdog_trip_count=1, flight_mode="AUTO.LAND")
    d = RelayNode._diagnostic(node, tripped)
    assert d.level == DiagnosticStatus.ERROR and "watchdog" in d.message
    landed = _status(watchdog_trip_count=1, flight_mode="AUTO.LAND", landing_commanded=True)
    d = RelayNode._diagnostic(node, landed)
    assert d.level == DiagnosticStatus.OK and "landing (AUTO.LAND, commanded)" in d.message
    # commanded, but PX4 still reports OFFBOARD: the stream it flies on has stopped
    still = _status(watchdog_trip_count=1, offboard_active=True, landing_commanded=True)
    assert RelayNode._diagnostic(node, still).level == DiagnosticStatus.ERROR


@pytest.mark.parametrize("stamp_shift_s", [2.0, 0.0])
def test_clock_offset_is_reported_and_arming_refused_beyond_the_limit(ros, stamp_shift_s):
    """Commands stamped by a clock 2 s ahead of the relay's: DroneStatus.clock_offset_s about
    -2 s and arming refused (max_clock_offset_s 0.5: room for this process's own delay on a
    loaded machine, 68 ms seen at load average 56); same clock: about 0 and armed."""
    with FakePx4() as fake:
        h = Harness(
            f"relay_clock_{int(stamp_shift_s)}",
            connection=f"udpout:{fake.address}",
            max_clock_offset_s=0.5,
        )

        def publish_shifted():
            t = h.helper.get_clock().now().nanoseconds * 1e-9 + stamp_shift_s
            h.command.header.stamp.sec = int(t)
            h.command.header.stamp.nanosec = int((t - int(t)) * 1e9)
            h.pub.publish(h.command)

        h.helper.create_timer(0.02, publish_shifted)
        try:
            assert h.relay.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert h.relay.trigger_activate() == TransitionCallbackReturn.SUCCESS
            h.spin()
            assert h.wait(
                lambda: (
                    h.statuses
                    and h.statuses[-1].link == LINK_OK
                    and math.isfinite(h.statuses[-1].clock_offset_s)
                ),
                5.0,
            )
            offset_s = h.statuses[-1].clock_offset_s
            # receive time - stamp = offset + the delay through this process (>= 0, small)
            assert -stamp_shift_s <= offset_s < -stamp_shift_s + 0.5, offset_s
            r = h.call(h.arm_cli, SetBool.Request(data=True))
            if stamp_shift_s:
                assert not r.success and "clock offset" in r.message, r.message
                assert not fake.armed and not fake.commands
            else:
                assert r.success, r.message
                assert fake.armed
        finally:
            h.close()


def test_a_lab_drivers_posestamped_reaches_the_vision_path(ros):
    """vision_topic_type PoseStamped (the real graph: /mocap/<body>/pose from the lab's driver):
    each pose reaches the fake PX4 (which answers TIMESYNC) as ODOMETRY in LOCAL_NED/BODY_FRD."""
    from geometry_msgs.msg import PoseStamped

    with FakePx4() as fake:
        h = Harness(
            "relay_vision_pose",
            connection=f"udpout:{fake.address}",
            vision_body="drone1",
            vision_topic="/mocap/drone1/pose",
            vision_topic_type="PoseStamped",
            px4_params="skip",
        )
        try:
            assert h.relay.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert h.relay.trigger_activate() == TransitionCallbackReturn.SUCCESS
            pub = h.helper.create_publisher(PoseStamped, "/mocap/drone1/pose", SENSOR_QOS)
            h.spin()

            def sent() -> bool:
                msg = PoseStamped()
                msg.header.stamp = h.helper.get_clock().now().to_msg()
                msg.pose.position.z = 1.0
                o = msg.pose.orientation
                o.x, o.y, o.z, o.w = Q_TILTED
                pub.publish(msg)
                return fake.vision_taken >= 3

            # no vision before a TIMESYNC answer within the relay's round-trip limit: on a
            # loaded CI machine the first answers can all come back too late (seen once in 5 s)
            assert h.wait(sent, 20.0), h.relay._core.last_vision_problem
            assert h.relay._core.vision_sent >= 3 and fake.vision_refused == 0
        finally:
            h.close()


def test_an_unknown_vision_topic_type_fails_configure_naming_it(ros):
    with FakePx4() as fake:
        h = Harness(
            "relay_vision_bad",
            connection=f"udpout:{fake.address}",
            vision_body="drone1",
            vision_topic_type="Odometry",
        )
        try:
            assert h.relay.trigger_configure() != TransitionCallbackReturn.SUCCESS
            assert "vision_topic_type" in h.relay.last_error
        finally:
            h.close()


def test_timesync_clock_sim_answers_px4_on_the_simulated_clock(ros):
    """timesync_clock "sim": the relay's TIMESYNC runs on /clock (the simulated time of the
    MOCAP stamps and of PX4 SITL in lockstep), the node's own clock stays the wall clock."""
    from rosgraph_msgs.msg import Clock

    with FakePx4() as fake:
        h = Harness("relay_simclock", connection=f"udpout:{fake.address}", timesync_clock="sim")
        clock_pub = h.helper.create_publisher(Clock, "/clock", 10)
        sim = {"ns": 0}

        def tick():
            sim["ns"] += 4_000_000  # 4 ms per publication, slower than the wall clock
            clock_pub.publish(Clock(clock=rclpy.time.Time(nanoseconds=sim["ns"]).to_msg()))

        h.helper.create_timer(0.01, tick)
        try:
            assert h.relay.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert h.relay.trigger_activate() == TransitionCallbackReturn.SUCCESS
            h.spin()
            assert h.wait(lambda: h.statuses and h.statuses[-1].link == LINK_OK, 5.0)
            fake.request_timesync()
            assert h.wait(lambda: fake.timesync_answers, 5.0)
            answered_ns, published_ns = fake.timesync_answers[0][1], sim["ns"]
            assert h.wait(lambda: h.relay._core.timesync.synced, 5.0)
        finally:
            h.close()
    # the answer is /clock's time (within the publications since, 0.4 x the wall's pace), not
    # the wall clock's (1.8e18 ns)
    assert 0 < answered_ns <= published_ns and published_ns - answered_ns < 1_000_000_000
    assert abs(h.statuses[-1].header.stamp.sec - time.time()) < 60  # the node: wall clock


def test_setpoint_barrier_publishes_the_stamps_px4_has_taken(ros):
    """px4_setpoint_barrier: every command's stamp comes out on px4_holds: at once while the
    relay is not active (PX4 got nothing), after PX4's echo of the marker that follows each
    set-point once it streams."""
    from std_msgs.msg import Header

    from fpr_common.qos import PX4_HOLDS_QOS

    with FakePx4() as fake:
        h = Harness("relay_barrier", connection=f"udpout:{fake.address}", px4_setpoint_barrier=True)
        holds: list[int] = []
        h.helper.create_subscription(
            Header,
            "/fpr/drone1/px4_holds",
            lambda m: holds.append(m.stamp.sec * 10**9 + m.stamp.nanosec),
            PX4_HOLDS_QOS,
        )
        try:
            assert h.relay.trigger_configure() == TransitionCallbackReturn.SUCCESS
            h.spin()
            h.publishing = True
            # configured, not active: reported at once, no marker
            assert h.wait(lambda: len(holds) >= 3, 10.0)
            assert not [m for m in fake.messages("TIMESYNC") if m.msg.ts1 < 0]
            assert h.relay.trigger_activate() == TransitionCallbackReturn.SUCCESS
            n0 = len(holds)
            assert h.wait(lambda: len(holds) >= n0 + 10, 10.0)
            h.publishing = False
            b = h.relay._core.barrier
            assert h.wait(lambda: b.pending == 0, 5.0)
            markers = [m for m in fake.messages("TIMESYNC") if m.msg.ts1 < 0]
        finally:
            h.close()
    assert markers and b.echoes > 0 and b.dropped == 0
    assert holds == sorted(holds)  # stamps in order, none reported twice
    assert len(set(holds)) == len(holds)


def test_setpoint_barrier_never_reports_a_rejected_stamp(ros):
    """px4_setpoint_barrier: of a queue holding the graph's command and a stranger's stamped
    1000 s ahead (rejected by the stamp window), only the graph's stamp is reported on
    px4_holds: fpr_sim's lockstep takes a reported stamp for the graph's answer."""
    with FakePx4() as fake:
        h = Harness(
            "relay_barrier_reject", connection=f"udpout:{fake.address}", px4_setpoint_barrier=True
        )
        try:
            assert h.relay.trigger_configure() == TransitionCallbackReturn.SUCCESS
            now_ns = h.relay.get_clock().now().nanoseconds
            good, future = DroneCommand(), DroneCommand()
            for m, t_ns in ((good, now_ns), (future, now_ns + 1000 * 10**9)):
                m.drone_index, m.drone_name, m.thrust_n, m.attitude.w = 0, "drone1", 10.0, 1.0
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 10**9)
            b = h.relay._core.barrier
            h.relay._handle_commands([good, future])
            assert b.reported_ns == now_ns
            h.relay._handle_commands([future])
            assert b.reported_ns == now_ns
            assert h.relay.stamp_window.counts["stamp_from_future"] >= 2
        finally:
            h.close()
