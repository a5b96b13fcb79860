"""The hover-thrust calibration's pure core (fpr_mavlink_bridge.hover_calibration) and the
command's input checks; its flight against PX4 SIH is in test_px4_sitl.py."""

from __future__ import annotations

import math

import pytest

from fpr_mavlink_bridge.hover_calibration import (
    G_M_S2,
    HoldGains,
    HoverSample,
    PointHold,
    SteadyLimits,
    calibrated_curve,
    cos_tilt,
    hover_point,
    q_from_thrust_direction,
    steady_problems,
    thrust_curve_yaml,
    yaw_of,
)
from fpr_mavlink_bridge.thrust_curve import ThrustCurve, load_thrust_curve


def _window(u, cos_t=1.0, accel=0.0, n=300, dt=0.02):
    return [HoverSample(i * dt, u, cos_t, 0.5 * accel * (i * dt) ** 2, 0.0) for i in range(n)]


def test_hover_point_of_a_steady_level_hover_is_the_mean_thrust():
    m = hover_point(_window(0.55), mdl_fac=0.1)
    assert m.u_hover == pytest.approx(0.55, abs=1e-12)
    assert m.accel_z_m_s2 == pytest.approx(0.0, abs=1e-12)
    assert steady_problems(m, SteadyLimits()) == []


def test_hover_point_corrects_tilt_and_vertical_acceleration():
    shape = ThrustCurve(1.0, 0.5, mdl_fac=0.2)
    # tilted by 10 deg: the vertical part of rel(u) holds the weight
    c = math.cos(math.radians(10.0))
    m = hover_point(_window(0.6, cos_t=c), mdl_fac=0.2)
    assert shape.relative_thrust(m.u_hover) == pytest.approx(shape.relative_thrust(0.6) * c)
    # accelerating up at 0.3 m/s^2: the hover needs g / (g + a) of that thrust
    m = hover_point(_window(0.6, accel=0.3), mdl_fac=0.2)
    assert m.accel_z_m_s2 == pytest.approx(0.3)
    want = shape.relative_thrust(0.6) * G_M_S2 / (G_M_S2 + 0.3)
    assert shape.relative_thrust(m.u_hover) == pytest.approx(want)
    assert any("accel" in p for p in steady_problems(m, SteadyLimits()))


def test_an_unsteady_or_short_window_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="at least 10"):
        hover_point(_window(0.5, n=3), 0.0)
    moving = [HoverSample(i * 0.02, 0.5, 1.0, 1.0 + 0.2 * i * 0.02, 0.3) for i in range(100)]
    problems = steady_problems(hover_point(moving, 0.0), SteadyLimits())
    text = "; ".join(problems)
    assert "hold window 2.0 s" in text and "vertical speed +0.200" in text
    assert "height error rms 0.300" in text


def _fly_point_mass(curve_says: ThrustCurve, true_hover_u: float, seconds: float):
    """A 1.05 kg drone whose thrust is linear in u (true hover at true_hover_u), a first-order
    thrust lag of 0.05 s (SIH_T_TAU), held at 1 m by PointHold through `curve_says`."""
    mass, dt = 1.05, 0.02
    t_max = mass * G_M_S2 / true_hover_u
    hold = PointHold(mass, (0.0, 0.0, 1.0), 0.3, HoldGains())
    z, vz, thrust = 0.0, 0.0, 0.0
    samples = []
    for i in range(int(seconds / dt)):
        cmd_n, q = hold.step((0.0, 0.0, z), (0.0, 0.0, vz), 1.0, dt)
        u, _ = curve_says.normalized_from_newtons(cmd_n)
        thrust += dt / 0.05 * (t_max * u - thrust)
        vz += (thrust / mass - G_M_S2) * dt
        z = max(z + vz * dt, 0.0)
        vz = vz if z > 0.0 else max(vz, 0.0)
        if i * dt > seconds - 6.0:
            samples.append(HoverSample(i * dt, u, 1.0, z, hold.error_enu_m[2]))
    return hover_point(samples, curve_says.mdl_fac), q


def test_the_point_hold_finds_the_true_hover_through_a_wrong_curve():
    shipped = ThrustCurve(10.297, 0.5961, mdl_fac=0.0)  # 4 % above the true hover below
    m, q = _fly_point_mass(shipped, true_hover_u=0.5720, seconds=20.0)
    assert m.u_hover == pytest.approx(0.5720, rel=1e-3)
    assert steady_problems(m, SteadyLimits()) == []
    assert yaw_of(q) == pytest.approx(0.3)  # the heading held


def test_thrust_direction_attitude_points_body_z_along_the_force():
    f = (1.0, -2.0, 9.0)
    q = q_from_thrust_direction(f, yaw_rad=1.0)
    x, y, z, w = q
    bz = (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))
    n = math.sqrt(sum(c * c for c in f))
    assert bz == pytest.approx(tuple(c / n for c in f))
    assert cos_tilt(q) == pytest.approx(9.0 / n)
    assert math.sqrt(sum(c * c for c in q)) == pytest.approx(1.0)


def test_the_written_curve_is_read_back_as_calibrated(tmp_path):
    base = ThrustCurve(10.297, 0.5961, mdl_fac=0.1, battery_compensation=True)
    curve = calibrated_curve(base, 10.3, 0.5712, mdl_fac=0.0)
    path = tmp_path / "thrust_curve.yaml"
    path.write_text(thrust_curve_yaml(curve, ["a header"]))
    back = load_thrust_curve(path)
    assert back == curve
    assert path.read_text().startswith("# a header\nthrust_curve:\n")
    assert calibrated_curve(base, 10.3, 0.5712).mdl_fac == 0.1  # the base's when not given


def test_the_command_refuses_bad_arguments(capsys):
    from fpr_mavlink_bridge.calibrate_thrust import calibrate, parse_args

    base = ["--connection", "udpin:127.0.0.1:1", "--out", "x.yaml"]
    for bad, why in (
        (["--mass-kg", "0"], "--mass-kg = 0.0: must be a finite value > 0"),
        (["--mass-kg", "nan"], "--mass-kg = nan"),
        (["--mass-kg", "1", "--height-m", "5"], "at most 3 m"),
    ):
        with pytest.raises(SystemExit):
            parse_args(base + bad)
        assert why in capsys.readouterr().err
    lines: list[str] = []
    args = parse_args(["--connection", "nowhere", "--out", "x.yaml", "--mass-kg", "1"])
    assert calibrate(args, log=lines.append) == 2
    assert "connection = 'nowhere': not understood" in lines[0]


def test_the_command_refuses_to_arm_a_px4_whose_offboard_loss_does_not_land():
    from fpr_mavlink_bridge.calibrate_thrust import calibrate, parse_args
    from fpr_mavlink_bridge.fake_px4 import FakePx4

    with FakePx4() as fake:
        fake.params["COM_OBL_RC_ACT"] = 0  # PX4's default: Position mode, blind without RC
        lines: list[str] = []
        args = parse_args(
            ["--connection", f"udpout:{fake.address}", "--mass-kg", "1.05", "--out", "x.yaml"]
        )
        assert calibrate(args, log=lines.append) == 1
        assert not fake.armed
    text = "\n".join(lines)
    assert "COM_OBL_RC_ACT = 0, needed 4" in text, text
    assert "--px4-params set" in text


def _fed_poses(body: str | None, msg, topic: str) -> list:
    """Publish msg on topic (every 0.1 s, 20 s at most) until the calibration's VisionFeed for
    `body` hands over a pose; what it handed over (empty: nothing came)."""
    import time

    import rclpy
    from rclpy.context import Context

    from fpr_common.qos import SENSOR_QOS
    from fpr_mavlink_bridge.calibrate_thrust import VisionFeed

    feed = VisionFeed(topic, body)
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("fpr_test_vision_feed", context=ctx)
    try:
        pub = node.create_publisher(type(msg), topic, SENSOR_QOS)
        got, end = [], time.monotonic() + 20.0
        while not got and time.monotonic() < end:
            pub.publish(msg)
            time.sleep(0.1)
            got = feed.drain()
    finally:
        feed.close()
        node.destroy_node()
        ctx.try_shutdown()
    return got


def test_the_vision_feed_hands_over_its_bodys_mocap_pose():
    """--vision-body: the body's pose from fpr_msgs/MocapFrame, with the frame's stamp [ns]."""
    from geometry_msgs.msg import Pose

    from fpr_msgs.msg import MocapFrame

    frame = MocapFrame(body_names=["drone1", "drone2"], poses=[Pose(), Pose()])
    frame.poses[1].position.x, frame.poses[1].position.z = 0.5, 1.25
    frame.poses[1].orientation.w = 1.0
    frame.header.stamp.sec, frame.header.stamp.nanosec = 12, 500
    got = _fed_poses("drone2", frame, "/fpr_test/calibration_mocap")
    assert got, "no pose from the MocapFrame topic in 20 s"
    p, q, stamp_ns = got[-1]
    assert p == (0.5, 0.0, 1.25) and q == (0.0, 0.0, 0.0, 1.0)
    assert stamp_ns == 12_000_000_500


def test_the_vision_feed_reads_a_lab_drivers_pose_topic_too():
    """--vision-pose-topic: a lab driver's geometry_msgs/PoseStamped (real.yaml's pose_topics)."""
    from geometry_msgs.msg import PoseStamped

    from fpr_mavlink_bridge.calibrate_thrust import parse_args

    with pytest.raises(SystemExit):
        parse_args(["--connection", "x", "--mass-kg", "1", "--out", "x.yaml", "--vision-body",
                    "drone2", "--vision-pose-topic", "/mocap/drone2/pose"])  # fmt: skip
    msg = PoseStamped()
    msg.pose.position.y, msg.pose.orientation.w = -0.3, 1.0
    msg.header.stamp.sec = 7
    got = _fed_poses(None, msg, "/fpr_test/calibration_pose")
    assert got and got[-1] == ((0.0, -0.3, 0.0), (0.0, 0.0, 0.0, 1.0), 7_000_000_000), got
