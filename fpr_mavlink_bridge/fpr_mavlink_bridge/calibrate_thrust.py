"""`fpr_calibrate_thrust`: measure one drone's hover thrust and write thrust_curve.yaml.

    fpr_calibrate_thrust --connection CONN --mass-kg M --out thrust_curve.yaml
                         [--curve BASE.yaml] [--mdl-fac F] [--height-m 1.0]
                         [--settle-s 6] [--hold-s 10] [--target-system 1]
                         [--px4-params check|set] [--vision-body drone2 | --vision-pose-topic T]

It flies: the drone alone (off the robot), in OFFBOARD attitude mode over MAVLink, as the relay
does. It takes off by height_m above where it stands, holds that point with a PID on PX4's own
local position (LOCAL_POSITION_NED), measures the normalized thrust of the steady hover over hold_s
(fpr_mavlink_bridge.hover_calibration), lands with PX4's AUTO.LAND and waits for the disarm.
The curve written is BASE (default: fpr_config's thrust_curve.yaml) with its hover point
replaced: hover_thrust_n = mass_kg * g at the measured hover_thrust_normalized (and mdl_fac,
when given). Nothing is written when the hover was not steady; exit code 0 only when written.
The hold and the measurement are only as good as PX4's position estimate: in the lab, MOCAP fed
as external vision (--vision-body forwards that body's pose from fpr_msgs/MocapFrame, as the
relay's vision_body does; --vision-pose-topic a lab driver's PoseStamped). Before it arms, PX4's
parameters are checked as the relay checks them (px4_params: an offboard loss must land):
refused naming each (check, the default), or set (set).
docs/px4.md, "Hover-thrust calibration".
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from fpr_mavlink_bridge.hover_calibration import (  # noqa: E402
    G_M_S2,
    HoldGains,
    HoverSample,
    PointHold,
    SteadyLimits,
    calibrated_curve,
    cos_tilt,
    hover_point,
    steady_problems,
    thrust_curve_yaml,
    yaw_of,
)
from fpr_mavlink_bridge.px4_events import EventCatalog  # noqa: E402
from fpr_mavlink_bridge.relay_core import (  # noqa: E402
    LINK_OK,
    PX4_REQUIREMENTS,
    VISION_REQUIREMENTS,
    Command,
    ConfigError,
    MavlinkLink,
    RelayConfig,
    RelayCore,
    px4_param_problems,
)
from fpr_mavlink_bridge.relay_params import load_relay_thrust_curve  # noqa: E402
from fpr_mavlink_bridge.thrust_curve import ThrustCurve  # noqa: E402

RATE_HZ = 50.0  # set-points [Hz], as the relay's setpoint_rate_hz
MAX_HEIGHT_ERROR_M = 0.5  # [m] PX4's height this far from the height held: stop, land
READY_TIMEOUT_S = 30.0  # [s] for PX4's pre-arm checks to pass after OFFBOARD


class CalibrationError(RuntimeError):
    """The calibration stopped; the message says where and why."""


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="fpr_calibrate_thrust",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--connection", required=True, help="udpin:HOST:PORT or DEVICE:BAUD")
    ap.add_argument("--mass-kg", type=float, required=True, help="the drone's flying mass [kg]")
    ap.add_argument("--out", required=True, help="thrust curve YAML to write")
    ap.add_argument("--curve", default="", help="curve to start from (default: fpr_config's)")
    ap.add_argument("--mdl-fac", type=float, help="curvature to write (default: the curve's)")
    ap.add_argument("--height-m", type=float, default=1.0, help="climb above the start [m]")
    ap.add_argument("--settle-s", type=float, default=6.0, help="hover before measuring [s]")
    ap.add_argument("--hold-s", type=float, default=10.0, help="measuring window [s]")
    ap.add_argument("--target-system", type=int, default=1, help="PX4 MAV_SYS_ID")
    ap.add_argument("--source-system", type=int, default=0, help="ours (default: target's)")
    ap.add_argument(
        "--px4-params", choices=("check", "set"), default="check", help="as the relay's px4_params"
    )
    ap.add_argument(
        "--px4-events-file", default="", help="PX4's all_events.json.xz: names PX4's reasons"
    )
    ap.add_argument("--vision-body", default="", help="MOCAP body fed to PX4 as external vision")
    ap.add_argument("--vision-topic", default="/mocap/frame", help="its fpr_msgs/MocapFrame topic")
    ap.add_argument(
        "--vision-pose-topic", default="", help="or a PoseStamped topic, e.g. /mocap/drone2/pose"
    )
    args = ap.parse_args(argv)
    for name in ("mass_kg", "height_m", "settle_s", "hold_s"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0.0):
            ap.error(f"--{name.replace('_', '-')} = {v}: must be a finite value > 0")
    if args.vision_body and args.vision_pose_topic:
        ap.error("--vision-body and --vision-pose-topic: one source of the drone's pose only")
    if args.height_m > 3.0:
        ap.error(f"--height-m = {args.height_m}: at most 3 m (a drone alone, near the floor)")
    return args


def base_curve(path: str) -> ThrustCurve:
    """The curve to calibrate: --curve's, else fpr_config's installed one (the relay's read)."""
    return load_relay_thrust_curve(path, "--curve")


class Flight:
    """One drone over a RelayCore: ticks it, sends the point hold's set-points at RATE_HZ."""

    def __init__(self, core: RelayCore, log=print) -> None:
        self.core = core
        self.log = log
        self.hold: PointHold | None = None
        self.thrust_n = 0.0
        self.q = (0.0, 0.0, 0.0, 1.0)
        self._last = time.monotonic()
        self._next = self._last
        self.vision: VisionFeed | None = None

    def close(self) -> None:
        if self.vision is not None:
            self.vision.close()
        self.core.close()

    def status(self):
        return self.core.status(time.monotonic())

    def tick(self) -> bool:
        """One pass; True when a set-point was computed and handed to the core."""
        now = time.monotonic()
        self.core.tick(now)
        if self.vision is not None:
            for p, q, stamp_ns in self.vision.drain():
                self.core.on_vision_pose(p, q, stamp_ns)
        for level, text in self.core.drain_events():
            self.log(f"[{level}] {text}")
        if now < self._next:
            return False
        dt, self._last = now - self._last, now
        self._next = now + 1.0 / RATE_HZ
        st = self.core.status(now)
        if self.hold is not None:
            if st.local_position_age_s > 0.5:
                raise CalibrationError(
                    f"PX4's local position is {st.local_position_age_s:.1f} s old: no height to "
                    "hold (landing)"
                )
            self.thrust_n, self.q = self.hold.step(
                st.local_position_enu_m, st.local_velocity_enu_m_s, cos_tilt(st.q_enu_flu_xyzw), dt
            )
        self.core.on_command(Command(0, "drone1", self.thrust_n, self.q), now)
        return True

    def run(self, seconds: float, until=None, each=None) -> bool:
        """Tick for `seconds`, or until until() (True then); each() after every set-point."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if self.tick() and each is not None:
                each()
            if until is not None and until():
                return True
            time.sleep(0.002)
        return until is None

    def request(self, make, what: str, timeout_s: float = 5.0) -> None:
        req = make(time.monotonic())
        self.run(timeout_s, until=lambda: req.done)
        if not req.success:
            raise CalibrationError(f"{what} refused: {req.message or 'no answer'}")


class VisionFeed:
    """The MOCAP pose of one body, from fpr_msgs/MocapFrame (`body` named), or from a lab
    driver's geometry_msgs/PoseStamped topic (`body` None), by rclpy in a thread of its own, for
    the main loop to forward (RelayCore is single-threaded). A pose source is anything with
    drain() -> [(p_enu_m, q_enu_flu_xyzw, exposure stamp [ns, wall clock])] and close()."""

    def __init__(self, topic: str, body: str | None) -> None:
        import threading

        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from fpr_common.qos import SENSOR_QOS
        from fpr_msgs.msg import MocapFrame

        self._lock = threading.Lock()
        self._poses: list[tuple[tuple, tuple, int]] = []
        self.body = body
        self._ctx = Context()  # its own: the caller's rclpy (a test's) is left alone
        rclpy.init(context=self._ctx)
        self._node = rclpy.create_node("fpr_calibrate_thrust", context=self._ctx)
        if body is None:
            self._node.create_subscription(PoseStamped, topic, self._on_pose, SENSOR_QOS)
        else:
            self._node.create_subscription(MocapFrame, topic, self._on_frame, SENSOR_QOS)
        self._ex = SingleThreadedExecutor(context=self._ctx)
        self._ex.add_node(self._node)
        self._thread = threading.Thread(target=self._ex.spin, daemon=True)
        self._thread.start()

    def _on_frame(self, msg) -> None:
        names = list(msg.body_names)
        if self.body in names:
            self._add(msg.poses[names.index(self.body)], msg.header.stamp)

    def _on_pose(self, msg) -> None:
        self._add(msg.pose, msg.header.stamp)

    def _add(self, pose, stamp) -> None:
        p, q = pose.position, pose.orientation
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        with self._lock:
            self._poses = (self._poses + [((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), stamp_ns)])[-5:]

    def drain(self) -> list[tuple[tuple, tuple, int]]:
        with self._lock:
            out, self._poses = self._poses, []
        return out

    def close(self) -> None:
        self._ex.shutdown()
        self._thread.join(timeout=5.0)
        self._node.destroy_node()
        self._ctx.try_shutdown()


def check_px4_params(fl: Flight, mode: str, vision: bool, log) -> None:
    """PX4_REQUIREMENTS (and with vision VISION_REQUIREMENTS) read; with mode "set" the wrong
    ones set. CalibrationError naming each parameter still wrong."""
    core = fl.core
    reqs = PX4_REQUIREMENTS + (VISION_REQUIREMENTS if vision else ())
    names = [r.name for r in reqs]
    for attempt in range(2 if mode == "set" else 1):
        for _ in range(10):
            missing = [n for n in names if n not in core.px4_params]
            if not missing:
                break
            core.request_params(missing)
            fl.run(0.5, until=lambda: all(n in core.px4_params for n in names))
        bad = [r for r in reqs if r.name in core.px4_params and not r.ok(core.px4_params[r.name])]
        if mode != "set" or not bad or attempt == 1:
            break
        for r in bad:
            log(f"[fpr_calibrate_thrust] setting PX4 {r.name} -> {r.wanted:g} ({r.why})")
            core.set_param(r)
    problems = px4_param_problems(core.px4_params, reqs)
    if problems:
        raise CalibrationError(
            "PX4 parameters: " + "; ".join(problems) + " (set them, or --px4-params set)"
        )


def calibrate(args: argparse.Namespace, log=print, vision=None) -> int:
    """Fly the calibration (module docstring); `vision`: a pose source (VisionFeed's interface)
    instead of --vision-body's. The exit code: 0 written, 1 not, 2 bad arguments."""
    try:
        base = base_curve(args.curve)
        cfg = RelayConfig(
            target_system=args.target_system,
            command_timeout_s=0.5,
            offboard_min_stream_s=0.5,
        )
        calibrated_curve(base, 1.0, 0.5, args.mdl_fac)  # --mdl-fac refused before any flight
        events = EventCatalog.load(args.px4_events_file) if args.px4_events_file else None
        link = MavlinkLink(args.connection, args.source_system or args.target_system, 191)
    except (ConfigError, ValueError) as exc:
        log(f"[fpr_calibrate_thrust] {exc}")
        return 2
    core = RelayCore(cfg, base, link, time.monotonic(), events=events)
    core.set_streaming_enabled(True, time.monotonic())
    fl = Flight(core, log)
    fl.vision = vision = _vision_source(args, vision)
    samples: list[HoverSample] = []
    flying = False
    try:
        p0, yaw = _preflight(fl, args, vision is not None, log)
        fl.run(0.7)  # zero thrust, level: the stream PX4 needs before OFFBOARD
        fl.request(core.request_offboard, "OFFBOARD")
        # PX4's pre-arm checks (SYS_STATUS) pass only once its estimator has converged, which a
        # position estimate alone does not say: an arm before is TEMPORARILY_REJECTED
        if not fl.run(READY_TIMEOUT_S, until=lambda: fl.status().ready_to_arm):
            raise CalibrationError(
                f"PX4 not ready to arm within {READY_TIMEOUT_S:g} s (its pre-arm checks in "
                "SYS_STATUS; its reasons are in the log above)"
            )
        fl.request(lambda now: core.request_arm(True, now), "arm")
        flying = True
        z_top = p0[2] + args.height_m
        fl.hold = PointHold(args.mass_kg, p0, yaw, HoldGains())
        t0 = time.monotonic()

        def check_height() -> None:  # a hold gone wrong (wind, a wrong estimate): land
            z = fl.status().local_position_enu_m[2]
            if abs(z - z_top) > MAX_HEIGHT_ERROR_M:
                raise CalibrationError(
                    f"PX4's height {z - p0[2]:.2f} m above the start, {args.height_m:g} m held: "
                    f"more than {MAX_HEIGHT_ERROR_M} m apart"
                )

        def climb() -> None:  # the target rises at 0.5 m/s: no jump in the demand
            z = p0[2] + 0.5 * (time.monotonic() - t0)
            fl.hold.target_enu_m = (p0[0], p0[1], min(z, z_top))
            fl.hold.target_vz_m_s = 0.5 if z < z_top else 0.0

        fl.run(args.height_m / 0.5, each=climb)
        fl.hold.target_enu_m = (p0[0], p0[1], z_top)
        fl.hold.target_vz_m_s = 0.0
        fl.run(args.settle_s, each=check_height)
        log(f"[fpr_calibrate_thrust] holding {args.height_m:.2f} m up; measuring {args.hold_s} s")
        t_hold = time.monotonic()

        def sample() -> None:
            s = fl.status()
            gain = base.battery_signal_gain(s.battery_voltage_v)  # full-battery equivalent
            samples.append(
                HoverSample(
                    time.monotonic() - t_hold,
                    s.last_thrust_normalized * gain,
                    cos_tilt(s.q_enu_flu_xyzw),
                    s.local_position_enu_m[2],
                    fl.hold.error_enu_m[2],
                )
            )

        fl.run(args.hold_s, each=lambda: (sample(), check_height()))
        fl.request(core.request_land, "AUTO.LAND")
    except (CalibrationError, KeyboardInterrupt) as exc:
        log(f"[fpr_calibrate_thrust] stopped: {exc or 'interrupted'}")
        if flying:
            _land(fl, log)
        fl.close()
        return 1
    fl.hold = None
    core.set_streaming_enabled(False, time.monotonic())  # PX4 lands in AUTO.LAND
    if not fl.run(60.0, until=lambda: not fl.status().armed):
        log("[fpr_calibrate_thrust] warning: not disarmed 60 s after AUTO.LAND")
    fl.close()
    return _write_curve(args, base, samples, log)


def _vision_source(args: argparse.Namespace, vision):
    """The pose source: `vision` when given, else --vision-body's or --vision-pose-topic's."""
    if vision is None and args.vision_body:
        vision = VisionFeed(args.vision_topic, args.vision_body)
    elif vision is None and args.vision_pose_topic:
        vision = VisionFeed(args.vision_pose_topic, None)
    return vision


def _preflight(fl: Flight, args: argparse.Namespace, with_vision: bool, log):
    """Wait for the autopilot and its position estimate, check its parameters; the start
    position ENU [m] and yaw [rad]."""
    if not fl.run(15.0, until=lambda: fl.status().link == LINK_OK):
        raise CalibrationError(f"no autopilot on {args.connection} within 15 s")
    if not fl.run(10.0, until=lambda: fl.status().local_position_age_s < 0.5):
        raise CalibrationError("PX4 sends no LOCAL_POSITION_NED: it has no position estimate")
    check_px4_params(fl, args.px4_params, with_vision, log)
    st = fl.status()
    p0 = st.local_position_enu_m
    yaw = yaw_of(st.q_enu_flu_xyzw) if any(st.q_enu_flu_xyzw) else 0.0
    return p0, yaw


def _write_curve(args: argparse.Namespace, base, samples: list[HoverSample], log) -> int:
    """Fit the hover point of `samples`, write the calibrated curve if the hover was steady;
    the exit code (0 written, 1 not)."""
    m = hover_point(samples, base.mdl_fac)
    problems = steady_problems(m, SteadyLimits(min_duration_s=min(4.0, 0.9 * args.hold_s)))
    hover_n = args.mass_kg * G_M_S2
    log(
        f"[fpr_calibrate_thrust] hover: u = {m.u_hover:.4f} for {hover_n:.3f} N "
        f"({m.n_samples} set-points over {m.duration_s:.1f} s; vz {m.vz_mean_m_s:+.3f} m/s, "
        f"accel {m.accel_z_m_s2:+.3f} m/s^2, height error rms {m.z_error_rms_m:.3f} m, "
        f"standard error {m.u_std_error:.4f}); the curve said "
        f"{base.normalized_from_newtons(hover_n)[0]:.4f}"
    )
    if problems:
        log("[fpr_calibrate_thrust] not a steady hover, nothing written: " + "; ".join(problems))
        return 1
    curve = calibrated_curve(base, hover_n, m.u_hover, args.mdl_fac)
    header = [
        f"Thrust curve of a {args.mass_kg:g} kg drone, calibrated at hover by "
        "fpr_calibrate_thrust (docs/px4.md):",
        f"u = {m.u_hover:.4f} held {args.height_m:g} m up for {m.duration_s:.1f} s; the "
        "format of config/params/thrust_curve.yaml.",
    ]
    Path(args.out).write_text(thrust_curve_yaml(curve, header))
    log(f"[fpr_calibrate_thrust] wrote {args.out}")
    return 0


def _land(fl: Flight, log) -> None:
    """After a failure in the air: AUTO.LAND, then wait for the disarm (PX4's land detector)."""
    fl.hold = None
    try:
        fl.request(fl.core.request_land, "AUTO.LAND")
    except CalibrationError as exc:
        log(f"[fpr_calibrate_thrust] {exc}: PX4's offboard-loss failsafe lands it")
    fl.core.set_streaming_enabled(False, time.monotonic())
    fl.run(60.0, until=lambda: not fl.status().armed)


def main(argv: list[str] | None = None) -> int:
    code = calibrate(parse_args(argv))
    if argv is None:
        sys.exit(code)
    return code


if __name__ == "__main__":
    main()
