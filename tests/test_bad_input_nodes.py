"""Bad input on every input topic and port of the graph's nodes (issue 9, part 2).

The nodes run as their own processes (as in a flight): fpr_mocap, fpr_estimator, fpr_controller
(autostart, timer trigger), one relay (its MAVLink peer is the bridge's FakePx4, which records
every message the relay sends) and fpr_sim in direct mode. The test publishes NaN/Inf fields,
non-unit quaternions, wrong array sizes, stamps from the future and the past, and a flood of
5000 commands, then checks: every process is still running, each bad input left a diagnostic
(counter or message), and no non-finite value ever left the relay towards the autopilot.
The simulator's MAVLink ports get random bytes and truncated frames (headless endpoint).
"""

from __future__ import annotations

import math
import os
import random
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / "config" / "params"


def _exe(pkg: str, name: str) -> str:
    from fpr_bringup.runner import executable_path

    return str(executable_path(pkg, name))


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    logs = tmp_path_factory.mktemp("bad_input_logs")
    from fpr_mavlink_bridge.fake_px4 import FakePx4

    px4 = FakePx4()  # the relay's autopilot: records every message the relay sends
    px4.__enter__()
    port = px4.port
    procs = {
        "fpr_mocap": [
            _exe("fpr_estimator", "fpr_mocap"),
            "--ros-args",
            "--params-file",
            str(PARAMS / "mocap.yaml"),
        ],
        "fpr_estimator": [
            _exe("fpr_estimator", "fpr_estimator"),
            "--ros-args",
            "--params-file",
            str(PARAMS / "estimator.yaml"),
            "-p",
            "rate_hz:=50.0",
        ],
        "fpr_controller": [
            _exe("fpr_controller", "fpr_controller"),
            "--ros-args",
            "--params-file",
            str(PARAMS / "controller.yaml"),
            "-p",
            "trajectory:=fault_hover",
            "-p",
            "rate_hz:=50.0",
        ],
        "relay1": [
            _exe("fpr_mavlink_bridge", "relay"),
            "--ros-args",
            "-r",
            "__node:=relay1",
            "--params-file",
            str(PARAMS / "relay.yaml"),
            "-p",
            f"connection:=udpout:127.0.0.1:{port}",
            "-p",
            "drone_name:=drone1",
        ],
        "fpr_sim": [
            _exe("fpr_sim", "sim_node"),
            "--ros-args",
            "--params-file",
            str(PARAMS / "sim.yaml"),
            "-p",
            "clock_mode:=realtime",
            "-r",
            "/clock:=/bad_input/clock",
        ],
    }
    running = {}
    for name, argv in procs.items():
        log = open(logs / f"{name}.log", "w")  # noqa: SIM115
        running[name] = (
            subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, start_new_session=True),
            logs / f"{name}.log",
        )
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bad_input_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got: dict[str, list] = {"diag": [], "cdiag": [], "status": []}
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from fpr_msgs.msg import ControllerDiagnostics, DroneStatus

    be = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    node.create_subscription(DiagnosticArray, "/diagnostics", got["diag"].append, be)
    node.create_subscription(
        ControllerDiagnostics, "/fpr/controller/diagnostics", got["cdiag"].append, be
    )
    node.create_subscription(DroneStatus, "/fpr/drone1/status", got["status"].append, be)

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)

    spin(6.0)  # discovery and start-up
    yield {
        "node": node,
        "spin": spin,
        "got": got,
        "procs": running,
        "px4": px4,
    }
    for p, _ in running.values():
        p.terminate()
    for p, _ in running.values():
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    px4.close()


def _alive(graph) -> None:
    for name, (p, log) in graph["procs"].items():
        assert p.poll() is None, f"{name} died:\n{log.read_text()[-3000:]}"


def _stamp(t_s: float):
    from builtin_interfaces.msg import Time

    ns = max(0, round(t_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _send_until(graph, send, done, timeout_s: float = 20.0, every_s: float = 0.5) -> bool:
    """send() again every `every_s` until done() holds (True) or `timeout_s` passes (False).

    Our writer seeing a node's reader does not mean that reader has matched our writer yet
    (discovery is not symmetric, and slow on a loaded machine): samples published in between
    are dropped, so a test that publishes its bad input once can miss the node entirely."""
    end = time.monotonic() + timeout_s
    while True:
        send()
        graph["spin"](every_s)
        if done():
            return True
        if time.monotonic() > end:
            return False


def _status_values(graph, name: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for arr in graph["got"]["diag"]:
        for st in arr.status:
            if st.name.startswith(name):
                out.update({kv.key: kv.value for kv in st.values})
                out["_message"] = st.message
    return out


def test_bad_mocap_poses_are_counted_and_nothing_crashes(graph):
    from geometry_msgs.msg import PoseStamped

    node = graph["node"]
    pub = node.create_publisher(PoseStamped, "/mocap/platform/pose", 10)
    graph["spin"](1.0)

    def send() -> None:
        now = time.time()
        cases = [
            (now, (math.nan, 0, 0.8), (0, 0, 0, 1)),
            (now + 0.01, (math.inf, 0, 0.8), (0, 0, 0, 1)),
            (now + 0.02, (0, 0, 0.8), (0, 0, 0, 2.0)),  # non-unit
            (now + 0.03, (0, 0, 0.8), (0, 0, 0, 0)),
            (now + 1e6, (0, 0, 0.8), (0, 0, 0, 1)),  # far future
            (1.0, (0, 0, 0.8), (0, 0, 0, 1)),  # far past
        ]
        for t, p, q in cases:
            m = PoseStamped()
            m.header.stamp = _stamp(t)
            m.header.frame_id = "world"
            m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(x) for x in p)
            o = m.pose.orientation
            o.x, o.y, o.z, o.w = (float(x) for x in q)
            pub.publish(m)

    def counted() -> bool:
        v = _status_values(graph, "fpr_mocap")
        return int(v.get("count_nan", 0)) > 0 and int(v.get("count_non_unit_quaternion", 0)) > 0

    _send_until(graph, send, counted)
    _alive(graph)
    v = _status_values(graph, "fpr_mocap")
    assert int(v.get("count_nan", 0)) > 0, v
    assert int(v.get("count_non_unit_quaternion", 0)) > 0, v


def test_bad_configurations_and_commands_reach_the_estimator_as_counted_rejections(graph):
    from fpr_msgs.msg import Configuration, DroneCommand

    node = graph["node"]
    pub = node.create_publisher(Configuration, "/fpr/mocap/configuration", 10)
    cpub = node.create_publisher(DroneCommand, "/fpr/drone1/command", 1)
    graph["spin"](1.0)

    def send() -> None:
        now = time.time()
        for i in range(5):
            _send_configurations(i, now)
        c = DroneCommand()
        c.header.stamp = _stamp(now)
        c.thrust_n = math.nan
        c.attitude.w = 1.0
        cpub.publish(c)

    def _send_configurations(i: int, now: float) -> None:
        for joints, z, w, t in (
            ([-0.95, -0.95, -0.95], 0.8, 1.0, now + 0.01 * i),  # a good one, to initialise
            ([-0.95, -0.95], 0.8, 1.0, now + 0.01 * i + 0.001),  # wrong size
            ([-0.95, math.nan, -0.95], 0.8, 1.0, now + 0.01 * i + 0.002),
            ([-0.95, -0.95, -0.95], math.inf, 1.0, now + 0.01 * i + 0.003),
            ([-0.95, -0.95, -0.95], 0.8, 3.0, now + 0.01 * i + 0.004),  # non-unit
            ([-0.95, -0.95, -0.95], 0.8, 1.0, 10.0),  # from the past
            ([-0.95, -0.95, -0.95], 0.8, 1.0, now + 1e5),  # from the future
        ):
            m = Configuration()
            m.header.stamp = _stamp(t)
            m.platform.position.z = z
            m.platform.orientation.w = w
            m.joint_positions = joints
            pub.publish(m)
            graph["spin"](0.01)

    def counts() -> dict[str, int]:
        v = _status_values(graph, "fpr_estimator")
        return {k: int(x) for k, x in v.items() if k.startswith("count_")}

    def counted() -> bool:
        r = counts()
        return sum(r.values()) >= 5 and r.get("count_bad_size", 0) > 0

    _send_until(graph, send, counted, every_s=1.0)
    _alive(graph)
    v = _status_values(graph, "fpr_estimator")
    rejections = counts()
    assert sum(rejections.values()) >= 5, v
    assert rejections.get("count_bad_size", 0) > 0, v


def test_bad_states_are_rejected_by_the_controller_with_a_message(graph):
    from fpr_msgs.msg import State

    node = graph["node"]
    pub = node.create_publisher(State, "/fpr/state", 1)
    graph["spin"](1.0)
    graph["got"]["cdiag"].clear()

    def send() -> None:
        now = time.time()
        for joints, jv, x, w in (
            ([-0.95, -0.95], [0.0, 0.0, 0.0], 0.0, 1.0),
            ([-0.95, -0.95, -0.95], [0.0, 0.0], 0.0, 1.0),
            ([-0.95, -0.95, -0.95], [0.0, 0.0, 0.0], math.nan, 1.0),
            ([-0.95, -0.95, -0.95], [0.0, 0.0, 0.0], 0.0, 7.0),
        ):
            m = State()
            m.header.stamp = _stamp(now)
            m.platform.position.x = x
            m.platform.position.z = 0.8
            m.platform.orientation.w = w
            m.joint_positions = joints
            m.joint_velocities = jv
            pub.publish(m)
            graph["spin"](0.05)

    _send_until(
        graph, send, lambda: any("state rejected" in d.message for d in graph["got"]["cdiag"])
    )
    graph["spin"](0.5)
    _alive(graph)
    msgs = " | ".join(d.message for d in graph["got"]["cdiag"])
    assert "state rejected" in msgs, msgs[-2000:]
    for d in graph["got"]["cdiag"]:
        assert all(math.isfinite(t) for t in d.thrust_n)


def test_relay_rejects_bad_commands_survives_a_flood_and_never_sends_nan(graph):
    from fpr_msgs.msg import DroneCommand

    node = graph["node"]
    pub = node.create_publisher(DroneCommand, "/fpr/drone1/command", 1)
    graph["spin"](1.0)

    def cmd(thrust, q, name="drone1", index=0):
        c = DroneCommand()
        c.header.stamp = _stamp(time.time())
        c.drone_index, c.drone_name, c.thrust_n = index, name, float(thrust)
        c.attitude.x, c.attitude.y, c.attitude.z, c.attitude.w = (float(v) for v in q)
        return c

    # good commands until the relay answers one with a set-point: the link is up end to end
    assert _send_until(
        graph,
        lambda: pub.publish(cmd(10.0, (0, 0, 0, 1))),
        lambda: len(graph["px4"].messages("SET_ATTITUDE_TARGET")) > 0,
        every_s=0.2,
    ), "the relay never sent a set-point for a good command"
    bad = [
        cmd(math.nan, (0, 0, 0, 1)),
        cmd(math.inf, (0, 0, 0, 1)),
        cmd(-3.0, (0, 0, 0, 1)),
        cmd(1e6, (0, 0, 0, 1)),
        cmd(10.0, (math.nan, 0, 0, 1)),
        cmd(10.0, (0, 0, 0, 3.0)),
        cmd(10.0, (0, 0, 0, 1), name="drone2", index=1),
    ]
    for c in bad:
        pub.publish(c)
        graph["spin"](0.05)
    # a flood: 5000 commands as fast as possible, good and bad interleaved
    rng = random.Random(9)
    t0 = time.monotonic()
    for i in range(5000):
        pub.publish(bad[i % len(bad)] if rng.random() < 0.5 else cmd(10.0, (0, 0, 0, 1)))
        if i % 500 == 0:
            graph["spin"](0.0)
    flood_s = time.monotonic() - t0
    # the status is published at status_rate_hz: wait for one that counts the rejections
    end = time.monotonic() + 10.0
    graph["spin"](1.0)
    while time.monotonic() < end:
        st = graph["got"]["status"]
        if st and st[-1].rejected_command_count >= len(bad):
            break
        graph["spin"](0.5)
    _alive(graph)
    st = graph["got"]["status"]
    assert st, "no DroneStatus from the relay"
    assert st[-1].rejected_command_count >= len(bad), st[-1].rejected_command_count
    v = _status_values(graph, "fpr_mavlink_bridge: drone1 relay")
    assert v.get("last_rejection") and int(v["rejected_commands"]) >= len(bad), v
    # every SET_ATTITUDE_TARGET the relay sent carries finite, in-range values
    sent = graph["px4"].messages("SET_ATTITUDE_TARGET")
    n_sp = len(sent)
    for r in sent:
        msg = r.msg
        assert all(math.isfinite(c) for c in msg.q), msg
        assert abs(math.sqrt(sum(c * c for c in msg.q)) - 1.0) < 1e-3, msg
        assert math.isfinite(msg.thrust) and 0.0 <= msg.thrust <= 1.0, msg
    assert not graph["px4"].bad_data
    assert n_sp > 0, "the relay sent no set-point for the good commands"
    print(f"flood: 5000 commands in {flood_s:.2f} s; {n_sp} set-points inspected")


def test_sim_direct_mode_rejects_nan_commands(graph):
    from fpr_msgs.msg import DroneCommand

    node = graph["node"]
    pub = node.create_publisher(DroneCommand, "/fpr/drone2/command", 1)
    # on a loaded machine discovery can take longer than a fixed wait: until the sim subscribes
    end = time.monotonic() + 15.0
    while pub.get_subscription_count() < 1 and time.monotonic() < end:
        graph["spin"](0.1)
    assert pub.get_subscription_count() >= 1, "fpr_sim never subscribed to /fpr/drone2/command"
    bad = []
    for t, w in ((math.nan, 1.0), (10.0, 5.0), (math.inf, 1.0)):
        c = DroneCommand()
        c.thrust_n, c.attitude.w = t, w
        bad.append(c)
    # Our side seeing the sim's reader does not mean the sim's reader has matched our writer yet
    # (discovery is not symmetric): a sample published in between is dropped. So the bad
    # commands are sent again until the sim logs a rejection (it logs once a second per drone).
    end = time.monotonic() + 20.0
    log = ""
    while time.monotonic() < end:
        for c in bad:
            pub.publish(c)
            graph["spin"](0.2)
        log = graph["procs"]["fpr_sim"][1].read_text()
        if "drone2: command rejected" in log:
            break
    _alive(graph)
    assert "drone2: command rejected" in log, log[-2000:]


# ------------------------------------------------------------------- sim MAVLink port garbage
def test_sim_mavlink_endpoint_survives_random_bytes_and_truncated_frames():
    from pymavlink import mavutil

    from fpr_model.description import load_description
    from fpr_sim.core import Simulator
    from fpr_sim.mavlink_endpoint import MavlinkEndpoint

    sim = Simulator(load_description("3dsr"))
    ep = MavlinkEndpoint(sim, 0, port=0)
    try:
        peer = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{ep.port}", source_system=1, source_component=191
        )
        rng = np.random.default_rng(4)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        good = peer.mav.set_attitude_target_encode(
            0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5
        ).pack(peer.mav)
        nan = peer.mav.set_attitude_target_encode(
            1, 1, 1, 7, [math.nan, 0.0, 0.0, 0.0], 0, 0, 0, math.nan
        ).pack(peer.mav)
        payloads = [
            bytes(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8))
            for _ in range(300)
        ]
        payloads += [good[: int(k)] for k in rng.integers(1, len(good) - 1, 100)]
        payloads += [b"\xfd" + bytes(rng.integers(0, 256, 40, dtype=np.uint8)) for _ in range(50)]
        for _ in range(5):  # well-formed frames with NaN attitude and thrust: rejected, counted
            sock.sendto(nan, ("127.0.0.1", ep.port))
        time.sleep(0.1)
        ep.poll()
        assert sim.px4[0].rejected_setpoints >= 5
        for pl in payloads:
            sock.sendto(pl, ("127.0.0.1", ep.port))
        time.sleep(0.2)
        for _ in range(20):
            ep.poll()
        assert ep.bad_data_count > 0
        assert sim.px4[0].last_setpoint is None or all(
            math.isfinite(c) for c in sim.px4[0].last_setpoint.attitude_xyzw or (0.0,)
        )
        # the endpoint still works: a valid set-point after the garbage is taken
        before = ep.setpoints_received
        sock.sendto(good, ("127.0.0.1", ep.port))
        time.sleep(0.1)
        for _ in range(5):
            ep.poll()
        assert ep.setpoints_received == before + 1
        sock.close()
        peer.close()
    finally:
        ep.close()
