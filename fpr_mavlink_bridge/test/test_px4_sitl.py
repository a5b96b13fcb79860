"""The relay against the real PX4 firmware (SITL, SIH quadrotor, stock parameters unless named).

Run alone: `tools/test -m px4_sitl`. Without PX4 (see px4_sitl.find_px4) these are skipped with
the reason. Each test starts its own PX4 instance(s) and stops them by PID.
"""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from fpr_mavlink_bridge import frames  # noqa: E402
from fpr_mavlink_bridge.px4_events import EventCatalog  # noqa: E402
from fpr_mavlink_bridge.relay_core import (  # noqa: E402
    LINK_LOST,
    LINK_OK,
    Command,
    MavlinkLink,
    RelayConfig,
    RelayCore,
    relay_health,
)
from fpr_mavlink_bridge.test.rotations import q_xyzw_from_rpy  # noqa: E402
from fpr_mavlink_bridge.thrust_curve import load_thrust_curve  # noqa: E402

pytestmark = [pytest.mark.px4_sitl, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
CURVE = load_thrust_curve(REPO / "config" / "params" / "thrust_curve.yaml")
LEVEL = (0.0, 0.0, 0.0, 1.0)


def rpy_from_q_wxyz(q) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


class Relay:
    """A RelayCore on one PX4 instance's onboard link, driven at 100 Hz by `run`."""

    def __init__(self, inst, px4_root: Path, connection: str = "", **cfg) -> None:
        defaults = dict(
            target_system=inst.system_id if inst is not None else 1,
            offboard_min_stream_s=0.3,
            ack_timeout_s=0.5,
            drone_index=0,
            drone_name="drone1",
        )
        defaults.update(cfg)
        self.cfg = RelayConfig(**defaults)
        link = MavlinkLink(connection or inst.onboard_listen, self.cfg.target_system, 191)
        self.before_tick = None  # called each loop (the emulated PX4's simulator steps)
        catalog = EventCatalog.load(px4_root / "etc" / "extras" / "all_events.json.xz")
        self.core = RelayCore(self.cfg, CURVE, link, time.monotonic(), events=catalog)
        self.core.set_streaming_enabled(True, time.monotonic())
        self.events: list[tuple[float, str, str]] = []
        self.modes: list[tuple[float, str, bool]] = []
        self.last_sent_s = -math.inf
        self.core.on_setpoint_sent = lambda _stamp: setattr(self, "last_sent_s", time.monotonic())

    def run(self, duration_s: float, cmd: Command | None = None, until=None) -> bool:
        """Tick (and command at 50 Hz when cmd) for duration_s or until until() is true."""
        end = time.monotonic() + duration_s
        next_cmd = time.monotonic()
        while True:
            now = time.monotonic()
            if cmd is not None and now >= next_cmd:
                self.core.on_command(cmd, now)
                next_cmd = now + 0.02
            if self.before_tick is not None:
                self.before_tick()
            self.core.tick(now)
            for level, text in self.core.drain_events():
                self.events.append((now, level, text))
            st = self.core.status(now)
            if not self.modes or self.modes[-1][1:] != (st.flight_mode, st.armed):
                self.modes.append((now, st.flight_mode, st.armed))
            if until is not None and until():
                return True
            if now >= end:
                return until is None
            time.sleep(0.01)

    def status(self):
        return self.core.status(time.monotonic())

    def request(self, make, cmd: Command | None, timeout_s: float = 3.0):
        req = make(time.monotonic())
        self.run(timeout_s, cmd, until=lambda: req.done)
        return req

    def wait_link(self, timeout_s: float = 10.0) -> None:
        assert self.run(timeout_s, until=lambda: self.status().link == LINK_OK), self.events

    def close(self) -> None:
        self.core.close()


class Gcs(threading.Thread):
    """Reads PX4's own telemetry on its GCS link (the reference the relay is compared with)."""

    def __init__(self, inst) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(
            inst.gcs_address, source_system=255, source_component=190
        )
        self.latest: dict[str, object] = {}
        self.stop = threading.Event()
        self.lock = threading.Lock()

    def run(self) -> None:
        next_hb = 0.0
        while not self.stop.is_set():
            if time.monotonic() >= next_hb:
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
                next_hb = time.monotonic() + 0.5
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is not None:
                with self.lock:
                    self.latest[m.get_type()] = (time.monotonic(), m)

    def get(self, kind: str):
        with self.lock:
            return self.latest.get(kind)

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=2.0)
        self.conn.close()


def hover_cmd(thrust_n: float, q=LEVEL) -> Command:
    return Command(0, "drone1", thrust_n, q)


def offboard_and_arm(relay: Relay, cmd: Command) -> tuple[float, float]:
    """Stream, switch to OFFBOARD, arm; returns the two answer times [s]."""
    relay.run(0.4, cmd)
    t0 = time.monotonic()
    req = relay.request(relay.core.request_offboard, cmd)
    t_off = time.monotonic() - t0
    assert req.success, (req.message, relay.events[-10:])
    t0 = time.monotonic()
    req = relay.request(lambda now: relay.core.request_arm(True, now), cmd)
    t_arm = time.monotonic() - t0
    assert req.success, (req.message, relay.events[-10:])
    return t_off, t_arm


def test_status_fields_match_px4s_own_telemetry(px4, px4_root):
    """Attitude, local position and battery in DroneStatus equal PX4's ATTITUDE and
    LOCAL_POSITION_NED read on its GCS link, converted NED/FRD -> ENU/FLU; no packet loss
    counted on a loss-free loopback link (issue 27, item 4)."""
    (inst,) = px4.start()
    gcs = Gcs(inst)
    gcs.start()
    relay = Relay(inst, px4_root)
    try:
        relay.wait_link()
        assert relay.run(5.0, until=lambda: gcs.get("ATTITUDE") and gcs.get("LOCAL_POSITION_NED"))
        relay.run(3.0)
        st = relay.status()
        _, att = gcs.get("ATTITUDE")
        _, lpos = gcs.get("LOCAL_POSITION_NED")
        loss = [t for _, lvl, t in relay.events if "DEGRADED" in t]
    finally:
        relay.close()
        gcs.close()
    q_ned_frd = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(st.q_enu_flu_xyzw)
    roll, pitch, yaw = (math.degrees(a) for a in rpy_from_q_wxyz(q_ned_frd))
    assert abs(wrap_deg(roll - math.degrees(att.roll))) < 0.5
    assert abs(wrap_deg(pitch - math.degrees(att.pitch))) < 0.5
    assert abs(wrap_deg(yaw - math.degrees(att.yaw))) < 0.5
    assert st.local_position_enu_m == pytest.approx(
        frames.vector_ned_to_enu((lpos.x, lpos.y, lpos.z)), abs=0.05
    )
    assert math.isfinite(st.battery_voltage_v) and 0.0 <= st.battery_remaining <= 1.0
    assert st.packet_loss_percent == 0.0 and not loss, (st.packet_loss_percent, loss)
    assert relay.core.ap_received > 500


def test_offboard_arm_and_attitude_signs(px4, px4_root):
    """OFFBOARD and arm accepted with no RC and no parameter change; roll +10 deg FLU ->
    PX4 +10, pitch +10 deg FLU -> PX4 -10, ENU yaw 30 deg -> NED 60 deg (PX4's
    ATTITUDE_TARGET echo)."""
    (inst,) = px4.start()
    relay = Relay(inst, px4_root)
    seen = {}

    try:
        relay.wait_link()
        t_off, t_arm = offboard_and_arm(relay, hover_cmd(3.0))
        for name, rpy_enu, want in (
            ("roll", (10.0, 0.0, 90.0), (10.0, 0.0, 0.0)),
            ("pitch", (0.0, 10.0, 90.0), (0.0, -10.0, 0.0)),
            ("yaw", (0.0, 0.0, 30.0), (0.0, 0.0, 60.0)),
        ):
            q = q_xyzw_from_rpy(*(math.radians(a) for a in rpy_enu))
            relay.run(0.5, hover_cmd(3.0, q))
            echo = relay.core.link.conn.messages.get("ATTITUDE_TARGET")
            seen[name] = (tuple(math.degrees(a) for a in rpy_from_q_wxyz(echo.q)), want)
        st = relay.status()
    finally:
        relay.close()
    assert t_off < 0.5 and t_arm < 0.5, (t_off, t_arm)
    assert st.armed and st.offboard_active
    for name, (got, want) in seen.items():
        for g, w in zip(got, want, strict=True):
            assert abs(wrap_deg(g - w)) < 0.05, (name, got, want)


def test_watchdog_then_px4_failsafe_into_land_and_commanded_land_disarms(px4, px4_root):
    """The watchdog stops streaming; PX4's own failsafe follows within COM_OF_LOSS_T + 0.3 s
    into AUTO.LAND (COM_OBL_RC_ACT 4, COM_FAIL_ACT_T 0, as the relay requires). A second
    flight lands on command, PX4 disarms, and the relay's diagnostics are OK after (item 6)."""
    (inst,) = px4.start(params={"COM_OBL_RC_ACT": 4, "COM_FAIL_ACT_T": 0})
    relay = Relay(inst, px4_root)
    climb = hover_cmd(12.0)  # ~1 m in a second: short landings
    try:
        relay.wait_link()
        offboard_and_arm(relay, climb)
        relay.run(1.0, climb)
        t_last = relay.last_sent_s
        # commands stop: the watchdog stops the stream, PX4 fails over
        assert relay.run(4.0, until=lambda: relay.status().flight_mode == "AUTO.LAND")
        failsafe = [e for e in relay.events if e[0] > t_last and e[1] != "info"]
        t_mode = next(t for t, mode, _ in relay.modes if mode == "AUTO.LAND")
        watchdog = [e for e in relay.events if "watchdog" in e[2]]
        assert relay.run(30.0, until=lambda: not relay.status().armed), relay.modes
        # flight 2: commanded landing
        offboard_and_arm(relay, climb)
        relay.run(0.8, climb)
        req = relay.request(relay.core.request_land, climb)
        assert req.success, req.message
        assert relay.run(30.0, until=lambda: not relay.status().armed), relay.modes
        relay.run(1.5)
        after = relay_health(relay.status(), True)
        modes = list(relay.modes)
    finally:
        relay.close()
    print("modes", [(round(t - t_last, 2), m, a) for t, m, a in modes])
    print("failsafe events", [(round(t - t_last, 3), lvl, txt) for t, lvl, txt in failsafe])
    assert watchdog and watchdog[0][0] - t_last < 0.1 + 0.05, watchdog
    # HEARTBEAT comes at 1 Hz: the mode is seen up to 1 s late; PX4's failsafe EVENT is not
    fs_events = [t for t, _, txt in failsafe if "Failsafe activated: switching to Land" in txt]
    assert fs_events and fs_events[0] - t_last < 1.0 + 0.3, failsafe
    assert t_mode - t_last < 1.0 + 0.3 + 1.05, modes
    assert after.level == "ok", after


def test_refused_arm_reason_reaches_the_relays_log_and_drone_status(px4, px4_root, capfd):
    """Stock PX4 parameters refused at activation (px4_params: check), set with "set".
    COM_ARMABLE 0: PX4 answers the relay node's arm with TEMPORARILY_REJECTED and says why
    only in EVENTs; the service answer, the node's log and DroneStatus carry the reason, after
    one attempt (no 'no COMMAND_ACK' retries, item 3)."""
    import rclpy
    from rclpy.lifecycle import TransitionCallbackReturn
    from std_srvs.srv import SetBool

    from fpr_mavlink_bridge.test.test_relay_node import Harness

    (inst,) = px4.start(params={"COM_ARMABLE": 0})
    rclpy.init()
    common = dict(
        connection=inst.onboard_listen,
        target_system=inst.system_id,
        px4_events_file=str(px4_root / "etc" / "extras" / "all_events.json.xz"),
    )
    # stock PX4: px4_params "check" (the default) refuses to activate, naming what is wrong
    h = Harness("relay_px4_check", **common)
    try:
        assert h.relay.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert h.relay.trigger_activate() != TransitionCallbackReturn.SUCCESS
        refused = h.relay.last_error
    finally:
        h.close()
    assert "COM_OBL_RC_ACT = 0, needed 4" in refused, refused
    assert "COM_FAIL_ACT_T = 5, needed 0" in refused, refused
    # "set": the relay sets them, PX4 confirms, the relay activates
    h = Harness("relay_px4_refusal", px4_params="set", **common)
    try:
        assert h.relay.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert h.relay.trigger_activate() == TransitionCallbackReturn.SUCCESS
        h.spin()
        assert h.wait(lambda: h.statuses and h.statuses[-1].link == LINK_OK, 10.0)
        t0 = time.monotonic()
        r = h.call(h.arm_cli, SetBool.Request(data=True))
        took = time.monotonic() - t0
        assert h.wait(lambda: "safety configuration" in h.statuses[-1].autopilot_message, 3.0)
        status = h.statuses[-1]
        params = dict(h.relay._core.px4_params)
    finally:
        h.close()
        rclpy.try_shutdown()
    assert params["COM_OBL_RC_ACT"] == 4 and params["COM_FAIL_ACT_T"] == 0.0, params
    log = capfd.readouterr().err
    assert not r.success and "TEMPORARILY_REJECTED" in r.message, r.message
    assert "Vehicle is in safety configuration" in r.message, r.message
    assert "Vehicle is in safety configuration" in log
    assert "no COMMAND_ACK" not in log
    assert not status.ready_to_arm  # PX4's SYS_STATUS pre-arm bit says so before any arm
    # one attempt and the reasons' wait (REASON_WAIT_S), not ack_timeout_s retries: 1.64 s on
    # a machine at load average 23, so the bound leaves room
    assert not status.armed and took < 3.0


def test_three_px4_instances_with_three_relays(px4, px4_root):
    """Three PX4s side by side (system ids differ), one relay each: all three linked, in
    OFFBOARD and armed at once, each relay seeing only its own autopilot."""
    insts = px4.start(count=3, params={"COM_DISARM_PRFLT": 30})
    relays = [Relay(i, px4_root, drone_index=0) for i in insts]
    cmd = hover_cmd(3.0)
    try:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not all(r.status().link == LINK_OK for r in relays):
            for r in relays:
                r.run(0.05)
        for r in relays:
            r.run(0.4, cmd)
        reqs = [r.core.request_offboard(time.monotonic()) for r in relays]
        for _ in range(300):
            for r in relays:
                r.run(0.01, cmd)
            if all(q.done for q in reqs):
                break
        arms = [r.core.request_arm(True, time.monotonic()) for r in relays]
        for _ in range(300):
            for r in relays:
                r.run(0.01, cmd)
            if all(q.done for q in arms):
                break
        # HEARTBEAT comes at 1 Hz: the new state is seen within a second or two
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            for r in relays:
                r.run(0.01, cmd)
            states = [r.status() for r in relays]
            if all(s.armed and s.offboard_active for s in states):
                break
        now = time.monotonic()
        hb_ages_s = [r.core.heartbeat_age_s(now) for r in relays]
        loss_percent = [r.core.packet_loss_percent(now) for r in relays]
        seen = [set(r.core.link.conn.sysid_state) - {0} for r in relays]  # 0: pymavlink's own
    finally:
        for r in relays:
            r.close()
    assert len({i.system_id for i in insts}) == 3
    assert all(q.success for q in reqs + arms), [q.message for q in reqs + arms]
    assert all(s.armed and s.offboard_active for s in states), states
    # three SIH PX4s on two cores drop some of their own sends (seen: 0-8 % of the sequence;
    # CI saw a link DEGRADED, which the relay rightly reports above 10 % loss or 1.5 s without
    # a heartbeat): what this test holds is that every link stays up, never LOST
    why = {"states": states, "heartbeat_age_s": hb_ages_s, "loss_percent": loss_percent}
    assert all(s.link != LINK_LOST for s in states), why
    assert seen == [{i.system_id} for i in insts], seen


def test_vision_fusion_ties_px4s_heading_and_position_to_the_fed_pose(px4, px4_root):
    """External vision: the relay feeds a MOCAP pose whose heading differs from PX4's own by
    25 deg (a world frame not aligned with north), as ODOMETRY at 50 Hz stamped through
    TIMESYNC; PX4's EKF2 (EKF2_EV_CTRL 11, EKF2_HGT_REF 3, no GPS, no magnetometer; PX4
    restarted with them) then reports the fed yaw within 1 deg and the fed position within
    2 cm, for 2 s on end."""
    params = {"EKF2_EV_CTRL": 11, "EKF2_HGT_REF": 3, "EKF2_GPS_CTRL": 0, "EKF2_MAG_TYPE": 5}
    (inst,) = px4.start()
    relay = Relay(inst, px4_root)
    try:
        relay.wait_link()
        relay.run(1.0)
        q0 = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(relay.status().q_enu_flu_xyzw)
        roll0, pitch0, yaw0 = rpy_from_q_wxyz(q0)
        for name, value in params.items():
            inst.param_set(name, value)
        px4.restart(inst)  # EKF2 chooses its aiding sources at start
        relay.wait_link()
        # the world: PX4's frame turned by 25 deg about down; the drone at rest in it
        yaw_world_ned = yaw0 + math.radians(25.0)
        q_ned = q_xyzw_from_rpy(roll0, pitch0, yaw_world_ned)  # xyzw, NED/FRD
        q_world_enu_flu = frames.q_ned_frd_to_enu_flu_xyzw(q_ned)
        p_world_enu = (0.40, -0.25, 0.0)
        start_err = abs(wrap_deg(math.degrees(yaw_world_ned - yaw0)))
        next_s, t_end, rates = time.monotonic(), time.monotonic() + 20.0, []
        ok_since = None
        while time.monotonic() < t_end:
            now = time.monotonic()
            if now >= next_s:
                next_s += 0.02
                if relay.core.on_vision_pose(p_world_enu, q_world_enu_flu, time.time_ns()):
                    rates.append(now)
            relay.run(0.005)
            st = relay.status()
            q = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(st.q_enu_flu_xyzw)
            yaw_err = abs(wrap_deg(math.degrees(rpy_from_q_wxyz(q)[2] - yaw_world_ned)))
            p_err = max(
                abs(a - b) for a, b in zip(st.local_position_enu_m, p_world_enu, strict=True)
            )
            if yaw_err < 1.0 and p_err < 0.02 and st.local_position_age_s < 0.2:
                ok_since = ok_since or now
                if now - ok_since > 2.0:
                    break
            else:
                ok_since = None
        sent, rtt = relay.core.vision_sent, relay.core.timesync.rtt_ns
    finally:
        relay.close()
    print("yaw err", yaw_err, "pos err", p_err, "sent", sent, "rtt", rtt)
    assert start_err >= 20.0
    assert sent > 100 and len(rates) / (rates[-1] - rates[0]) >= 45.0
    assert yaw_err < 1.0 and p_err < 0.02 and ok_since is not None, (yaw_err, p_err)


def _loss_on_the_ground(relay: Relay) -> tuple[list[tuple[float, str, bool]], float]:
    """Armed in OFFBOARD on the ground at low thrust, then the commands stop: the modes after
    the last set-point [s], until PX4 disarmed (or 15 s), and when the arm was accepted."""
    relay.wait_link(15.0)
    relay.run(0.6, hover_cmd(2.0))  # the emulated PX4 wants 0.5 s of stream (sim.yaml)
    offboard_and_arm(relay, hover_cmd(2.0))
    t_arm = time.monotonic()
    # HEARTBEAT at 1 Hz: until the relay has seen both
    armed = relay.run(3.0, hover_cmd(2.0), until=lambda: relay.status().offboard_active)
    assert armed and relay.status().armed, relay.modes
    t_last = relay.last_sent_s
    relay.run(15.0, until=lambda: not relay.status().armed)
    before = [e for e in relay.modes if e[0] < t_last][-1:]  # the mode at the last set-point
    after = [e for e in relay.modes if e[0] >= t_last]
    return [(t - t_last, m, a) for t, m, a in before + after], t_arm - t_last


def test_parity_emulated_px4_against_real_px4_on_an_offboard_loss(px4, px4_root):
    """One scenario against PX4 SITL and against fpr_sim's emulated PX4, both with the relay's
    parameters (COM_OBL_RC_ACT 4, COM_FAIL_ACT_T 0), armed on the ground (the emulated one on
    its stand): the same modes in the same order (OFFBOARD armed -> AUTO.LAND armed -> OFFBOARD
    disarmed after the landing), the failsafe within 1.5 s of each other (HEARTBEAT at 1 Hz on
    both)."""
    from dataclasses import replace

    from fpr_model.description import load_description
    from fpr_sim.autopilot import Px4StateMachine
    from fpr_sim.core import Simulator
    from fpr_sim.mavlink_endpoint import MavlinkEndpoint

    (inst,) = px4.start(params={"COM_OBL_RC_ACT": 4, "COM_FAIL_ACT_T": 0})
    relay = Relay(inst, px4_root)
    try:
        real, real_arm = _loss_on_the_ground(relay)
    finally:
        relay.close()
    sim = Simulator(load_description("3dsr"))
    # sim.yaml's failsafe (the value the relay requires of PX4), not the code's PX4 default
    sim.px4[0] = Px4StateMachine(replace(sim.cfg.offboard, failsafe_action="land"))
    ep = MavlinkEndpoint(sim, 0)
    t0 = time.monotonic()

    def step() -> None:  # simulated time follows the wall clock
        ep.poll()
        for _ in range(5):  # at most 5 periods a tick: a slow machine lags, never stalls
            if sim.time_s >= time.monotonic() - t0:
                break
            sim.step_control_period()
        ep.send_due()

    relay = Relay(None, px4_root, connection=f"udpout:127.0.0.1:{ep.port}")
    relay.before_tick = step
    try:
        emulated, emulated_arm = _loss_on_the_ground(relay)
    finally:
        relay.close()
        ep.close()
    lag_s = time.monotonic() - t0 - sim.time_s
    print("real", [(round(t, 2), m, a) for t, m, a in real])
    print("sim lag behind the wall clock at the end [s]", round(lag_s, 2))
    print("emulated", [(round(t, 2), m, a) for t, m, a in emulated])

    def seq(modes):  # from the mode at the last set-point on
        out = [(m, a) for _, m, a in modes]
        return out[out.index(("OFFBOARD", True)) :] if ("OFFBOARD", True) in out else out

    want = [("OFFBOARD", True), ("AUTO.LAND", True), ("OFFBOARD", False)]
    assert seq(real) == want and seq(emulated) == want, (real, emulated)
    # the failsafe after the last set-point within 1.5 s; the disarm of the landing on the
    # ground (COM_DISARM_LAND 2 s after the land detector) comes later on PX4 (measured 7 s
    # after the failsafe, ours 2.5 s: PX4's land detector takes ~5 s there, ours 0.5 s)
    real, emulated = real[-3:], emulated[-3:]
    assert abs(real[1][0] - emulated[1][0]) < 1.5, (real, emulated)
    assert emulated[1][0] < emulated[2][0] <= real[2][0] + 0.5, (real, emulated)
    assert real_arm < 0 and emulated_arm < 0


def _px4_params(inst, names: list[str], timeout_s: float = 10.0) -> dict[str, float]:
    """PX4's own values of `names`, read with PARAM_REQUEST_READ on its GCS link."""
    conn = mavutil.mavlink_connection(inst.gcs_address, source_system=255, source_component=190)
    got: dict[str, float] = {}
    end = time.monotonic() + timeout_s
    next_ask = 0.0
    try:
        while len(got) < len(names) and time.monotonic() < end:
            if time.monotonic() >= next_ask:
                conn.mav.heartbeat_send(6, 8, 0, 0, 4)
                for n in names:
                    if n not in got:
                        conn.mav.param_request_read_send(inst.system_id, 1, n.encode(), -1)
                next_ask = time.monotonic() + 0.5
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
            if m is not None and m.param_id in names:
                got[m.param_id] = m.param_value
    finally:
        conn.close()
    assert len(got) == len(names), (names, got)
    return got


class SihTruthAsMocap(threading.Thread):
    """The lab's MOCAP on PX4 SIH: SIH's ground truth (HIL_STATE_QUATERNION, asked for at 50 Hz
    on PX4's GCS link) as world ENU / body FLU poses, the world's origin where the first sample
    was; a pose source for fpr_calibrate_thrust (its VisionFeed's interface)."""

    def __init__(self, inst) -> None:
        super().__init__(daemon=True)
        self.inst = inst
        self.conn = mavutil.mavlink_connection(
            inst.gcs_address, source_system=255, source_component=190
        )
        self.poses: list = []
        self.count = 0
        self.offset_ns: int | None = None
        self.lock = threading.Lock()
        self.stop = threading.Event()

    def run(self) -> None:
        origin, next_ask = None, 0.0
        while not self.stop.is_set():
            if time.monotonic() >= next_ask:
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
                if self.count == 0:  # MAV_CMD_SET_MESSAGE_INTERVAL HIL_STATE_QUATERNION 20 ms
                    self.conn.mav.command_long_send(
                        self.inst.system_id, 1, 511, 0, 115, 20000, 0, 0, 0, 0, 0
                    )
                next_ask = time.monotonic() + 1.0
            m = self.conn.recv_match(type="HIL_STATE_QUATERNION", blocking=True, timeout=0.05)
            if m is None:
                continue
            lat, lon = math.radians(m.lat * 1e-7), math.radians(m.lon * 1e-7)
            origin = origin or (lat, lon, m.alt * 1e-3)
            north = (lat - origin[0]) * 6_378_137.0
            east = (lon - origin[1]) * 6_378_137.0 * math.cos(origin[0])
            up = m.alt * 1e-3 - origin[2]
            w, x, y, z = m.attitude_quaternion
            q = frames.q_ned_frd_to_enu_flu_xyzw((x, y, z, w))
            # stamped at exposure, as a lab's MOCAP: PX4's sample time on our clock, through
            # the smallest (receipt - sample time) seen (a late receipt is not a late pose)
            lag = time.time_ns() - m.time_usec * 1000
            self.offset_ns = lag if self.offset_ns is None else min(self.offset_ns, lag)
            stamp_ns = m.time_usec * 1000 + self.offset_ns
            with self.lock:
                self.poses = [*self.poses[-4:], ((east, north, up), q, stamp_ns)]
                self.count += 1

    def drain(self) -> list:
        with self.lock:
            out, self.poses = self.poses, []
        return out

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=2.0)
        self.conn.close()


def test_hover_thrust_within_2_percent_after_calibration(px4, px4_root, tmp_path):
    """fpr_calibrate_thrust on PX4 SIH flying a 1.05 kg quadrotor with 4.5 N per rotor (the
    project curve's 18 N, but linear): the written curve's normalized thrust for the drone's
    weight is within 2 % of SIH's true hover thrust u_true = SIH_MASS g / (4 SIH_T_MAX)
    (SIH's quadrotor: thrust = SIH_T_MAX times the sum of the four motor outputs; PX4 gives each
    motor the collective normalized thrust unchanged when level, THR_MDL_FAC 0), the 2 % relative
    to u_true, every value read back from PX4. The shipped curve (mdl_fac 0.1) is more than 2 %
    off on this plant: the calibration closes the gap. PX4's position comes from a MOCAP stand-in
    fed as external vision, as in the lab."""
    from fpr_mavlink_bridge.calibrate_thrust import calibrate, parse_args
    from fpr_mavlink_bridge.hover_calibration import G_M_S2

    # the lab's setup: PX4 told where it is by MOCAP (here SIH's own ground truth) through
    # external vision, EKF2 restarted without GPS and magnetometer; with GPS and barometer,
    # SIH's estimate was off by up to 0.27 m/s in vertical speed and 0.25 m in height
    # (EKF2_EV_DELAY 50 ms: the poses' age on arrival, within PX4's fusion horizon)
    params = {"EKF2_EV_CTRL": 11, "EKF2_HGT_REF": 3, "EKF2_GPS_CTRL": 0, "EKF2_MAG_TYPE": 5}
    params["EKF2_EV_DELAY"] = 50
    (inst,) = px4.start(params={"SIH_MASS": 1.05, "SIH_T_MAX": 4.5, **params})
    px4.restart(inst)
    p = _px4_params(inst, ["SIH_MASS", "SIH_T_MAX", "THR_MDL_FAC"])
    assert p["THR_MDL_FAC"] == 0.0, p
    weight_n = p["SIH_MASS"] * G_M_S2
    u_true = weight_n / (4.0 * p["SIH_T_MAX"])
    before = CURVE.normalized_from_newtons(weight_n)[0]
    out = tmp_path / "thrust_curve.yaml"
    args = [
        "--connection",
        inst.onboard_listen,
        "--target-system",
        str(inst.system_id),
        "--mass-kg",
        f"{p['SIH_MASS']:.6f}",
        "--mdl-fac",
        "0",
        "--px4-params",
        "set",  # stock PX4: an offboard loss would switch to Position mode
        "--px4-events-file",
        str(px4_root / "etc" / "extras" / "all_events.json.xz"),
        "--curve",
        str(REPO / "config" / "params" / "thrust_curve.yaml"),
        "--out",
        str(out),
    ]
    lines: list[str] = []
    for _ in range(2):  # a hover the command calls unsteady (a stall of this loaded machine)
        mocap = SihTruthAsMocap(inst)
        mocap.start()
        code = calibrate(parse_args(args), log=lines.append, vision=mocap)  # closes mocap
        print("\n".join(ln for ln in lines if "fpr_calibrate_thrust" in ln))
        if code == 0 or "not a steady hover" not in lines[-1]:
            break
        lines.clear()
    assert code == 0, "\n".join(lines[-30:])
    after = load_thrust_curve(out).normalized_from_newtons(weight_n)[0]
    print(f"SIH hover u_true {u_true:.4f}: shipped curve {before:.4f}, calibrated {after:.4f}")
    assert abs(after - u_true) / u_true < 0.02, (after, u_true)
    assert abs(before - u_true) / u_true > 0.02, (before, u_true)
