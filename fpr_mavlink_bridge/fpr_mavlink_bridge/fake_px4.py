"""A minimal PX4 stand-in on a loopback UDP socket, for the relay's tests and benchmark.

Not the simulator's emulated autopilot (fpr_sim owns that): this peer only does what the tests
need to observe the relay from the outside, following PX4's offboard rules where they matter:
- records every message it receives with its arrival time (time.monotonic);
- sends HEARTBEAT (1 Hz), SYS_STATUS and ATTITUDE_QUATERNION (10 Hz) once it knows its peer;
- answers COMMAND_LONG arm/disarm and DO_SET_MODE with COMMAND_ACK (or never, or with a chosen
  result), refuses OFFBOARD without a live set-point stream, and leaves OFFBOARD when set-points
  stop for `offboard_loss_timeout_s` (PX4's COM_OF_LOSS_T failsafe) into the mode of its
  COM_OBL_RC_ACT (params; 4 = AUTO.LAND as the relay requires, 0 = POSCTL as PX4's default);
- disarms after COM_DISARM_PRFLT unless a test set `taken_off`, refuses an in-air disarm unless
  forced (param2 21196), and after a failsafe's disarm reports the OFFBOARD it had again;
- optionally signs what it sends with its own key, and then drops (as BAD_DATA) every received
  frame that is unsigned or signed with another key;
- one peer owns the link, as in the simulator's emulated PX4 (fpr_sim.mavlink_endpoint): the
  first address a datagram came from (or `peer_addr`); datagrams from any other address are
  dropped and counted (foreign_datagrams) until the owner has been silent OWNER_SILENT_S;
- refusing with TEMPORARILY_REJECTED, says why in an EVENT (PX4's way; id REFUSAL_EVENT_ID),
  again when asked with MAV_CMD_RUN_PREARM_CHECKS; SYS_STATUS's pre-arm health bit
  (MAV_SYS_STATUS_PREARM_CHECK) is set unless it refuses so;
- answers a TIMESYNC request (tc1 = 0) with tc1 = its clock [ns] (its boot time, or a test's
  clock_ns) and ts1 echoed (MAVLink Time Synchronization Protocol v2, as PX4's Timesync); sends
  PX4's requests when asked (request_timesync) and keeps the answers;
- its estimate can start off the truth by `initial_heading_error_deg` (about down); ODOMETRY
  (MAV_FRAME_LOCAL_NED / MAV_FRAME_BODY_FRD) is external vision and pulls the reported heading
  and position to the fed pose, first order with VISION_TIME_CONSTANT_S; without it the error
  stays.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import threading
import time
from dataclasses import dataclass

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from fpr_mavlink_bridge import frames, px4  # noqa: E402
from fpr_mavlink_bridge.px4_events import encode_event  # noqa: E402

mavlink = mavutil.mavlink

#: the EVENT a refusing fake sends (PX4's "check_armable_configuration", level error), so a
#: test can check the reason reaches the relay; the text is in PX4's event metadata
REFUSAL_EVENT_ID = 0x01797473
REFUSAL_EVENT_TEXT = "Vehicle is in safety configuration"
#: SYS_STATUS health bit: the pre-arm checks pass (PX4 sets it when it can arm)
PREARM_CHECK = mavlink.MAV_SYS_STATUS_PREARM_CHECK
#: the link's owner may change after this much silence from it [s]: a restarted relay comes from
#: a new port (the emulated PX4's rule, fpr_sim.mavlink_endpoint.OWNER_SILENT_S)
OWNER_SILENT_S = 2.0
#: time constant [s] of the estimate's pull to the fed vision pose: PX4 SIH's EKF2 took a 25 deg
#: heading error to 0.009 deg within 2.2 s (test_px4_sitl's vision fusion test), so at least
#: as fast as 2.2 s / ln(25 / 0.009) = 0.28 s
VISION_TIME_CONSTANT_S = 0.25
#: a longer gap between two vision poses counts as this much pull [s] (no jump after a pause)
VISION_MAX_STEP_S = 0.1


def _wrap_rad(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


@dataclass
class Received:
    """One message the fake autopilot received: arrival time [s, monotonic] and the message."""

    t: float
    msg: object


class _Writer:
    def __init__(self, owner: FakePx4) -> None:
        self.owner = owner

    def write(self, buf: bytes) -> None:
        addr = self.owner.peer_addr
        if addr is not None:
            self.owner.sock.sendto(bytes(buf), addr)


class FakePx4:
    """Fake PX4 on 127.0.0.1:<port> (port 0 = pick a free one). Use as a context manager."""

    def __init__(
        self,
        port: int = 0,
        ack_policy: str = "accept",
        signing_key: bytes | None = None,
        peer_addr: tuple[str, int] | None = None,
        offboard_loss_timeout_s: float = 0.5,
        system: int = 1,
        component: int = 1,
        send_telemetry: bool = True,
        initial_heading_error_deg: float = 0.0,
    ) -> None:
        if not math.isfinite(initial_heading_error_deg):
            raise ValueError(
                f"initial_heading_error_deg must be finite: {initial_heading_error_deg}"
            )
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.005)
        self.port = self.sock.getsockname()[1]
        self.peer_addr = peer_addr  # learnt from the first packet unless given
        self._peer_heard_t = time.monotonic() if peer_addr is not None else -1e9
        #: datagrams dropped because they came from another address than the link's owner
        self.foreign_datagrams = 0
        self.ack_policy = ack_policy  # "accept" | "none" | "deny" | "temporarily_rejected"
        self.offboard_loss_timeout_s = offboard_loss_timeout_s
        self.send_telemetry = send_telemetry
        self.mav = mavlink.MAVLink(_Writer(self), srcSystem=system, srcComponent=component)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 1
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        self.received: list[Received] = []
        self.bad_data: list[Received] = []
        self.commands: list[Received] = []
        self.armed = False
        self.custom_mode = px4.custom_mode(px4.MAIN_MODE_POSCTL)
        self.q_ned_frd_wxyz = (1.0, 0.0, 0.0, 0.0)
        #: LOCAL_POSITION_NED (north, east, down) [m] and [m/s]; tests may set them
        self.local_position_ned_m = (0.0, 0.0, 0.0)
        self.local_velocity_ned_m_s = (0.0, 0.0, 0.0)
        self.battery_voltage_mv = 12300
        #: the estimate minus the truth: heading about down [rad], position NED [m]
        self.heading_error_rad = math.radians(initial_heading_error_deg)
        self.position_error_ned_m = (0.0, 0.0, 0.0)
        self._last_vision_t = -1e9
        #: ODOMETRY taken as vision, and refused (another frame, non-finite or non-unit)
        self.vision_taken = 0
        self.vision_refused = 0
        self._last_setpoint_t = -1e9
        self._event_seq = 0
        #: a test says when the (physics-less) drone took off; else PX4 disarms it after
        #: COM_DISARM_PRFLT
        self.taken_off = False
        self._armed_t = -1e9
        self._mode_before_failsafe: int | None = None
        #: PX4 parameters answered to PARAM_REQUEST_READ / PARAM_SET (a configured drone)
        self.params: dict[str, float] = {
            "COM_OBL_RC_ACT": 4,
            "COM_FAIL_ACT_T": 0.0,
            "COM_OF_LOSS_T": 1.0,
            "COM_DISARM_PRFLT": 10.0,
        }
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake_px4", daemon=True)
        self._t0 = time.monotonic()
        #: its clock for TIMESYNC [ns]: its boot time; a test gives PX4 SITL's (simulated)
        self.clock_ns = lambda: time.monotonic_ns() - int(self._t0 * 1e9)
        #: TIMESYNC answers to its own requests: (ts1 sent, tc1 answered, received) [ns]
        self.timesync_answers: list[tuple[int, int, int]] = []

    # --- lifecycle ------------------------------------------------------------------------------
    def __enter__(self) -> FakePx4:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.sock.close()

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    # --- queries (thread-safe copies) -------------------------------------------------------
    def messages(self, kind: str | None = None) -> list[Received]:
        with self._lock:
            return [r for r in self.received if kind is None or r.msg.get_type() == kind]

    def wait_for(self, predicate, timeout_s: float) -> bool:
        """Poll predicate() until true or timeout; returns its last value."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.01)
        return bool(predicate())

    @property
    def offboard(self) -> bool:
        return px4.main_mode(self.custom_mode) == px4.MAIN_MODE_OFFBOARD

    # --- the loop -------------------------------------------------------------------------------
    def _run(self) -> None:
        next_hb = next_tlm = time.monotonic()
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                data, addr = b"", None
            except OSError:
                break
            now = time.monotonic()
            if data and self._owns_link(addr, now):
                self._parse(data, now)
            if self.peer_addr is None:
                continue
            if self.offboard and now - self._last_setpoint_t > self.offboard_loss_timeout_s:
                # PX4's failsafe by COM_OBL_RC_ACT: 0 Position (PX4's default), 4 Land, 5 Hold
                act = int(self.params["COM_OBL_RC_ACT"])
                self._mode_before_failsafe = self.custom_mode
                self.custom_mode = {
                    4: px4.custom_mode(px4.MAIN_MODE_AUTO, px4.AUTO_SUB_MODE_LAND),
                    5: px4.custom_mode(px4.MAIN_MODE_AUTO, px4.AUTO_SUB_MODE_LOITER),
                }.get(act, px4.custom_mode(px4.MAIN_MODE_POSCTL))
            prflt = float(self.params["COM_DISARM_PRFLT"])
            if self.armed and not self.taken_off and 0 <= prflt < now - self._armed_t:
                self._disarm()  # PX4: "Disarmed by auto preflight disarming"
            if now >= next_hb:
                next_hb = now + 1.0
                self._send_heartbeat()
            if self.send_telemetry and now >= next_tlm:
                next_tlm = now + 0.1
                self._send(
                    self.mav.attitude_quaternion_encode(
                        self._boot_ms(), *self.estimated_q_ned_frd_wxyz(), 0.0, 0.0, 0.0
                    )
                )
                p_est = tuple(
                    a + b
                    for a, b in zip(
                        self.local_position_ned_m, self.position_error_ned_m, strict=True
                    )
                )
                self._send(
                    self.mav.local_position_ned_encode(
                        self._boot_ms(), *p_est, *self.local_velocity_ned_m_s
                    )
                )
                # PX4's pre-arm health bit: set when an arm would be accepted
                ready = 0 if self.ack_policy == "temporarily_rejected" else PREARM_CHECK
                self._send(
                    self.mav.sys_status_encode(
                        0, 0, ready, 0, self.battery_voltage_mv, -1, 76, 0, 0, 0, 0, 0, 0
                    )
                )

    def estimated_q_ned_frd_wxyz(self) -> tuple[float, float, float, float]:
        """The reported attitude: the true one turned by heading_error_rad about down."""
        if self.heading_error_rad == 0.0:
            return tuple(self.q_ned_frd_wxyz)
        c, s = math.cos(self.heading_error_rad / 2), math.sin(self.heading_error_rad / 2)
        w, x, y, z = self.q_ned_frd_wxyz
        # (c, 0, 0, s) * q: a turn about the world's down axis
        return (c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w)

    def _on_odometry(self, m, now: float) -> None:
        """External vision (PX4's EKF2 with EKF2_EV_CTRL yaw and position): the estimate's
        heading and position errors decay toward the fed pose's, first order."""
        q = (m.q[0], m.q[1], m.q[2], m.q[3])
        p = (m.x, m.y, m.z)
        frames_ok = (m.frame_id, m.child_frame_id) == (
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_BODY_FRD,
        )
        finite = all(math.isfinite(v) for v in q + p)
        if not frames_ok or not finite or abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 0.05:
            self.vision_refused += 1
            return
        dt = min(max(now - self._last_vision_t, 0.0), VISION_MAX_STEP_S)
        self._last_vision_t = now
        gain = 1.0 - math.exp(-dt / VISION_TIME_CONSTANT_S)
        target = _wrap_rad(frames.yaw_ned_frd_rad(q) - frames.yaw_ned_frd_rad(self.q_ned_frd_wxyz))
        self.heading_error_rad = _wrap_rad(
            self.heading_error_rad + gain * _wrap_rad(target - self.heading_error_rad)
        )
        self.position_error_ned_m = tuple(
            e + gain * (v - t - e)
            for e, v, t in zip(self.position_error_ned_m, p, self.local_position_ned_m, strict=True)
        )
        self.vision_taken += 1

    def request_timesync(self) -> None:
        """A TIMESYNC request as PX4 sends them (tc1 = 0, ts1 = its clock [ns])."""
        self._send(self.mav.timesync_encode(0, self.clock_ns()))

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000)

    def _send(self, msg) -> None:
        try:
            self.mav.send(msg)
        except OSError:
            pass

    def _send_heartbeat(self) -> None:
        base = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            px4.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        )
        self._send(
            self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_PX4,
                base,
                self.custom_mode,
                mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY,
            )
        )

    def send_heartbeat_now(self) -> None:
        """Send one HEARTBEAT at once (tests that need the state quickly)."""
        self._send_heartbeat()

    def _parse(self, data: bytes, now: float) -> None:
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:
            msgs = []
        # One datagram = whole frames; drop a truncated tail like the relay does.
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        for m in msgs:
            rec = Received(now, m)
            with self._lock:
                if m.get_type() == "BAD_DATA":
                    self.bad_data.append(rec)
                    continue
                self.received.append(rec)
            kind = m.get_type()
            if kind == "SET_ATTITUDE_TARGET":
                self._last_setpoint_t = now
            elif kind in ("PARAM_REQUEST_READ", "PARAM_SET"):
                name = m.param_id.rstrip(chr(0))
                if kind == "PARAM_SET" and name in self.params:
                    v = m.param_value
                    if m.param_type == mavlink.MAV_PARAM_TYPE_INT32:
                        v = struct.unpack("<i", struct.pack("<f", v))[0]
                    self.params[name] = v
                if name in self.params:
                    v = float(self.params[name])
                    self._send(
                        self.mav.param_value_encode(
                            name.encode(), v, mavlink.MAV_PARAM_TYPE_REAL32, len(self.params), 0
                        )
                    )
            elif kind == "TIMESYNC" and m.tc1 == 0:
                self._send(self.mav.timesync_encode(max(self.clock_ns(), 1), m.ts1))
            elif kind == "TIMESYNC":
                with self._lock:
                    self.timesync_answers.append((int(m.ts1), int(m.tc1), self.clock_ns()))
            elif kind == "ODOMETRY":
                self._on_odometry(m, now)
            elif kind == "COMMAND_LONG":
                with self._lock:
                    self.commands.append(rec)
                self._on_command(m, now)

    def _disarm(self) -> None:
        """Disarm; after a failsafe PX4 returns to the mode the user had (OFFBOARD)."""
        self.armed = False
        if self._mode_before_failsafe is not None:
            self.custom_mode, self._mode_before_failsafe = self._mode_before_failsafe, None

    def _owns_link(self, addr: tuple[str, int], now: float) -> bool:
        """Whether a datagram from `addr` is the owner's (a silent owner hands the link over)."""
        if self.peer_addr is not None and addr != self.peer_addr:
            if now - self._peer_heard_t < OWNER_SILENT_S:
                self.foreign_datagrams += 1
                return False
        self.peer_addr = addr
        self._peer_heard_t = now
        return True

    def send_event(self, event_id: int, level: int) -> None:
        """Send one EVENT (410) frame as PX4 does (raw: the pinned dialect lacks it)."""
        if self.peer_addr is None:
            return
        self._event_seq += 1
        frame = encode_event(
            self.mav.seq,
            self.mav.srcSystem,
            self.mav.srcComponent,
            event_id,
            self._boot_ms(),
            self._event_seq,
            level,
        )
        self.mav.seq = (self.mav.seq + 1) % 256
        try:
            self.sock.sendto(frame, self.peer_addr)
        except OSError:
            pass

    def _on_command(self, m, now: float) -> None:
        if self.ack_policy == "none":
            return
        result = mavlink.MAV_RESULT_ACCEPTED
        if m.command == mavlink.MAV_CMD_RUN_PREARM_CHECKS:
            self._send(
                self.mav.command_ack_encode(
                    m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()
                )
            )
            if self.ack_policy == "temporarily_rejected":
                self.send_event(REFUSAL_EVENT_ID, 3)
            return
        if self.ack_policy == "deny":
            result = mavlink.MAV_RESULT_DENIED
        elif self.ack_policy == "temporarily_rejected":
            result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        elif m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 > 0.5:
                if not self.armed:
                    self._armed_t, self.taken_off = now, False
                self.armed = True
            elif self.armed and self.taken_off and int(m.param2) != 21196:
                result = mavlink.MAV_RESULT_DENIED  # PX4: "Disarming denied: not landed"
            else:
                self._disarm()
        elif m.command == mavlink.MAV_CMD_DO_SET_MODE:
            main = int(m.param2)
            if main == px4.MAIN_MODE_OFFBOARD and now - self._last_setpoint_t > 0.5:
                result = mavlink.MAV_RESULT_DENIED  # PX4: no offboard signal
            elif int(m.param1) & px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self.custom_mode = px4.custom_mode(main, int(m.param3))
            else:
                result = mavlink.MAV_RESULT_UNSUPPORTED
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._send(
            self.mav.command_ack_encode(
                m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()
            )
        )
        if result == mavlink.MAV_RESULT_ACCEPTED:
            self._send_heartbeat()
