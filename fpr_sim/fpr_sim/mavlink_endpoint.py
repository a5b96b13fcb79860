"""One emulated PX4 per drone on its own UDP port (MAVLink 2, pymavlink), poll-based, no rclpy.

It behaves like PX4 for the offboard subset the relay uses (fpr_mavlink_bridge):
- HEARTBEAT (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, PX4 custom main/sub mode, armed flag);
- COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM and MAV_CMD_DO_SET_MODE (PX4 main mode 6 = OFFBOARD)
  answered by COMMAND_ACK; arming is refused without a live set-point stream, OFFBOARD until
  set-points have streamed for offboard_min_stream_s; any other command: MAV_RESULT_UNSUPPORTED;
- SET_ATTITUDE_TARGET: quaternion NED/FRD (w x y z), body rates FRD, normalized thrust, type_mask
  honoured (attitude-ignore -> body-rate set-point, throttle-ignore keeps the last thrust);
- the offboard-loss failsafe (COM_OF_LOSS_T) of the state machine in autopilot.py;
- telemetry ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, SYS_STATUS (battery);
- optional MAVLink 2 signing: with a key, unsigned or wrongly signed packets are dropped and
  counted (signature_rejected_count);
- one peer owns the link: the first address a valid message came from; datagrams from any other
  address are dropped and counted (foreign_datagrams), and telemetry goes to the owner only
  (pymavlink's udpin side would answer every address it ever heard from); after OWNER_SILENT_S
  of silence from the owner, the next valid message's sender owns it (a restarted relay);
- each datagram is parsed on its own: a truncated frame at its end is dropped and counted
  (truncated_frames), never joined to the next datagram (which delayed valid frames behind it);
- garbage counts (bad_data_count, truncated_frames, foreign_datagrams) go to the sim's log and
  diagnostics (garbage_report).
The endpoint listens (udpin) on its port; like any udpin side it can send only after it has heard
from its peer, so the relay connects with udpout:<host>:<port>. All times are simulated time:
time_boot_ms is the simulated time in ms, which the lockstep gate compares against t_k. (Except
that HEARTBEAT also comes at least once per wall-clock heartbeat period: the relay's link monitor
runs on the wall clock, and a lockstep sim slower than real time would look like a lost link.)
"""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported, or it speaks MAVLink 1

from pymavlink import mavutil  # noqa: E402

from fpr_mavlink_bridge import frames, px4  # noqa: E402
from fpr_mavlink_bridge.mavlink_link import sign_and_refuse_unsigned  # noqa: E402
from fpr_mavlink_bridge.px4_events import encode_event  # noqa: E402
from fpr_sim.autopilot import MAV_RESULT_UNSUPPORTED, Setpoint  # noqa: E402
from fpr_sim.core import Simulator  # noqa: E402

ml = mavutil.mavlink
# PX4's event ids (etc/extras/all_events.json.xz): commander_arm_denied_resolve_failures,
# commander_disarm_denied_not_landed, the arming check "No offboard signal"
EVENT_ARM_DENIED = 0x0102089D
EVENT_DISARM_DENIED_NOT_LANDED = 0x018AB9B5
EVENT_NO_OFFBOARD_SIGNAL = 0x012F1DC7
#: the owner of the link may change after this much silence from it [s, wall clock]: a relay
#: restarted after a crash comes from a new port; a stranger while the relay lives does not
OWNER_SILENT_S = 2.0
MASK_ROLL_RATE_IGNORE = 1
MASK_PITCH_RATE_IGNORE = 2
MASK_YAW_RATE_IGNORE = 4
MASK_THROTTLE_IGNORE = 64
MASK_ATTITUDE_IGNORE = 128


class MavlinkEndpoint:
    """The MAVLink side of drone `index`'s emulated PX4 (system id index + 1, component 1)."""

    def __init__(
        self,
        sim: Simulator,
        index: int,
        *,
        bind_address: str = "127.0.0.1",
        port: int = 0,
        signing_key: bytes | None = None,
        telemetry_rate_hz: float = 50.0,
        heartbeat_rate_hz: float = 1.0,
        sys_status_rate_hz: float = 2.0,
        hold_setpoints: bool = False,
    ) -> None:
        if not (0 <= port <= 65535):
            raise ValueError(f"mavlink port {port}: must be in [0, 65535]")
        self.sim = sim
        self.index = index
        self.sysid = index + 1
        self.conn = mavutil.mavlink_connection(
            f"udpin:{bind_address}:{port}",
            source_system=self.sysid,
            source_component=ml.MAV_COMP_ID_AUTOPILOT1,
        )
        self.signing = signing_key is not None
        if signing_key is not None:  # as the relay's link does: rejects counted, not dropped
            sign_and_refuse_unsigned(self.conn, signing_key, "mavlink_signing_key_file")
        self.port = int(self.conn.port.getsockname()[1])
        self.periods = {
            "heartbeat": 1.0 / heartbeat_rate_hz,
            "telemetry": 1.0 / telemetry_rate_hz,
            "sys_status": 1.0 / sys_status_rate_hz,
        }
        self._next = dict.fromkeys(self.periods, 0.0)
        self._heartbeat_wall_s = -math.inf
        self.last_setpoint_stamp_s = -math.inf
        # lockstep (time_boot_ms is simulated time): a set-point stamped further than this ahead
        # of the simulated time is dropped and counted; it would end every lockstep wait [s]
        self.stamp_window_s = math.inf
        self.future_stamp_count = 0
        # hold_setpoints: a set-point is kept until release() lets through the ones stamped up
        # to a time (the sim's pipelined lockstep applies each answer one period late)
        self.hold_setpoints = bool(hold_setpoints)
        self._held: list[tuple[float, Setpoint]] = []
        self.setpoints_received = 0
        self.conn.mav.robust_parsing = True  # garbage becomes BAD_DATA (counted), never raises
        self.owner: tuple[str, int] | None = None
        self.foreign_datagrams = 0
        self._owner_heard_s = -math.inf
        self._event_seq = 0
        self.truncated_frames = 0
        self.bad_data_count = 0
        self.blackout_dropped = 0  # messages discarded during a scripted link blackout
        self.vision_taken = 0  # ODOMETRY taken as external vision
        self.vision_refused = 0  # ODOMETRY in another frame, non-finite or non-unit

    # ------------------------------------------------------------------------------ receive
    @property
    def peer_known(self) -> bool:
        return self.owner is not None

    @property
    def signature_rejected_count(self) -> int:
        return int(self.conn.mav.signing.reject_count) if self.signing else 0

    @property
    def blacked_out(self) -> bool:
        """Inside a scripted link blackout (FaultSchedule.mavlink_blackouts): the radio is gone,
        nothing is received or sent."""
        return self.sim.faults.link_blacked_out(self.index, self.sim.flight_time_s)

    def poll(self, max_messages: int = 1000) -> int:
        """Handle every datagram waiting on the socket (at the simulator's current time), each
        parsed on its own; only the owner's (see the module doc). Garbage becomes BAD_DATA
        (counted); a frame pymavlink cannot even unpack is counted and dropped, never raised."""
        n = 0
        sock, mav = self.conn.port, self.conn.mav
        while n < max_messages:
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.bad_data_count += 1
                break
            n += 1
            if self.blacked_out:
                self.blackout_dropped += 1
                continue
            if self.owner is not None and addr != self.owner:
                if time.monotonic() - self._owner_heard_s < OWNER_SILENT_S:
                    self.foreign_datagrams += 1
                    continue
                self.owner = None  # the owner went silent (a restarted relay): a new peer
            try:
                msgs = mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - a malformed datagram must not stop the sim
                msgs = []
                self.bad_data_count += 1
            if mav.buf_len() > 0:
                self.truncated_frames += 1
            mav.buf, mav.buf_index = bytearray(), 0
            mav.expected_length = ml.HEADER_LEN_V1 + 2
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    self.bad_data_count += 1
                    continue
                if self.owner is None:
                    self._take_owner(addr)
                self._owner_heard_s = time.monotonic()
                self.conn.post_message(msg)
                self._handle(msg)
        return n

    def _take_owner(self, addr: tuple[str, int]) -> None:
        self.owner = addr
        self.conn.clients = {addr}
        self.conn.clients_last_alive = {addr: time.time()}
        self.conn.last_address = addr

    def garbage_report(self) -> str:
        """One line of what was dropped on this link ("" when nothing was)."""
        counts = {
            "bad data": self.bad_data_count,
            "truncated frames": self.truncated_frames,
            "datagrams from a stranger": self.foreign_datagrams,
            "badly signed": self.signature_rejected_count,
        }
        parts = [f"{v} {k}" for k, v in counts.items() if v]
        return f"drone{self.index + 1} MAVLink: dropped " + ", ".join(parts) if parts else ""

    def _handle(self, msg) -> None:
        t = msg.get_type()
        if t == "BAD_DATA":
            self.bad_data_count += 1
        elif t == "SET_ATTITUDE_TARGET":
            if msg.target_system in (0, self.sysid):
                self._on_attitude_target(msg)
        elif t == "COMMAND_LONG":
            if msg.target_system in (0, self.sysid):
                self._on_command(msg)
        elif t == "TIMESYNC" and msg.tc1 == 0:
            # MAVLink Time Synchronization v2 (PX4's Timesync): our boot time [ns], ts1 echoed
            self.conn.mav.timesync_send(max(round(self.sim.time_s * 1e9), 1), msg.ts1)
        elif t == "ODOMETRY":
            self._on_odometry(msg)

    def _on_odometry(self, msg) -> None:
        """External vision in MAV_FRAME_LOCAL_NED / MAV_FRAME_BODY_FRD: pulls the heading
        estimate to the fed pose's (Px4StateMachine.on_vision_heading); others are counted."""
        q = tuple(float(v) for v in msg.q)
        ok = (msg.frame_id, msg.child_frame_id) == (ml.MAV_FRAME_LOCAL_NED, ml.MAV_FRAME_BODY_FRD)
        if not ok or not all(math.isfinite(v) for v in q) or abs(math.hypot(*q) - 1.0) > 0.05:
            self.vision_refused += 1
            return
        q_true = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(self.sim.drone_state(self.index).quat_xyzw)
        self.sim.px4[self.index].on_vision_heading(
            self.sim.time_s, frames.yaw_ned_frd_rad(q), frames.yaw_ned_frd_rad(q_true)
        )
        self.vision_taken += 1

    def _on_attitude_target(self, msg) -> None:
        sm = self.sim.px4[self.index]
        last = sm.last_setpoint
        mask = int(msg.type_mask)
        thrust = float(msg.thrust)
        if mask & MASK_THROTTLE_IGNORE:
            thrust = last.thrust_normalized if last is not None else 0.0
        elif math.isfinite(thrust):
            thrust = min(max(thrust, 0.0), 1.0)  # PX4 clamps the normalized thrust
        rates_frd = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        ignore = (MASK_ROLL_RATE_IGNORE, MASK_PITCH_RATE_IGNORE, MASK_YAW_RATE_IGNORE)
        rates_frd = tuple(
            0.0 if mask & b else float(r) for r, b in zip(rates_frd, ignore, strict=True)
        )
        rates_flu = (rates_frd[0], -rates_frd[1], -rates_frd[2])
        if mask & MASK_ATTITUDE_IGNORE:
            if all(mask & b for b in ignore):
                att = last.attitude_xyzw if last is not None else None
                if att is None and last is None:
                    return  # nothing to hold: thrust alone without any attitude is ignored
            else:
                att = None  # body-rate set-point
        else:
            q = tuple(float(c) for c in msg.q)
            if not all(math.isfinite(c) for c in q):
                sm.rejected_setpoints += 1
                return
            nrm = math.sqrt(sum(c * c for c in q))
            if abs(nrm - 1.0) > 1e-3:
                sm.rejected_setpoints += 1
                return
            att = frames.q_ned_frd_wxyz_to_enu_flu_xyzw(q)
        stamp_s = msg.time_boot_ms / 1000.0
        if stamp_s > self.sim.time_s + self.stamp_window_s:
            self.future_stamp_count += 1
            sm.rejected_setpoints += 1
            return
        sp = Setpoint(thrust, att, rates_flu)
        if self.hold_setpoints:
            self._held.append((stamp_s, sp))
            self.last_setpoint_stamp_s = max(self.last_setpoint_stamp_s, stamp_s)
        elif self.sim.set_setpoint(self.index, sp):
            self.setpoints_received += 1
            self.last_setpoint_stamp_s = max(self.last_setpoint_stamp_s, stamp_s)

    def release(self, up_to_stamp_s: float) -> int:
        """hold_setpoints: hand the autopilot every held set-point stamped <= up_to_stamp_s, in
        the order received (the newest of them is the one in force); later ones stay held.
        Returns how many were released."""
        if not self._held:
            return 0
        keep, n = [], 0
        for stamp_s, sp in self._held:
            if stamp_s <= up_to_stamp_s + 1e-9:
                n += 1
                if self.sim.set_setpoint(self.index, sp):
                    self.setpoints_received += 1
            else:
                keep.append((stamp_s, sp))
        self._held = keep
        return n

    def _on_command(self, msg) -> None:
        sm = self.sim.px4[self.index]
        now = self.sim.time_s
        cmd = int(msg.command)
        if cmd == ml.MAV_CMD_COMPONENT_ARM_DISARM:
            result = sm.command_arm(now, msg.param1 > 0.5, forced=int(msg.param2) == 21196)
        elif cmd == ml.MAV_CMD_DO_SET_MODE:
            if int(msg.param1) & px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = sm.command_set_mode(now, int(msg.param2), int(msg.param3))
            else:
                result = MAV_RESULT_UNSUPPORTED
        elif cmd == ml.MAV_CMD_RUN_PREARM_CHECKS:
            result = ml.MAV_RESULT_ACCEPTED
        else:
            result = MAV_RESULT_UNSUPPORTED
        self.conn.mav.command_ack_send(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        # PX4 says why in EVENTs (ids of PX4's event metadata): a refused arm, a refused
        # disarm; asked (RUN_PREARM_CHECKS), the arming check that fails
        if cmd == ml.MAV_CMD_COMPONENT_ARM_DISARM and result != ml.MAV_RESULT_ACCEPTED:
            if msg.param1 > 0.5:
                self._send_event(EVENT_ARM_DENIED, 2)
            else:
                self._send_event(EVENT_DISARM_DENIED_NOT_LANDED, 2)
        elif cmd == ml.MAV_CMD_RUN_PREARM_CHECKS and not sm.stream_alive(now):
            self._send_event(EVENT_NO_OFFBOARD_SIGNAL, 3)

    def _send_event(self, event_id: int, level: int) -> None:
        if not self.peer_known:
            return
        self._event_seq += 1
        mav = self.conn.mav
        frame = encode_event(
            mav.seq,
            self.sysid,
            1,
            event_id,
            self._time_boot_ms(),
            self._event_seq,
            level,
            signing=mav.signing if self.signing else None,
        )
        mav.seq = (mav.seq + 1) % 256
        self.conn.write(frame)

    # ------------------------------------------------------------------------------ send
    def send_due(self) -> None:
        """Send the telemetry due at the simulator's current time (only once a peer spoke)."""
        if not self.peer_known or self.blacked_out:
            return
        now = self.sim.time_s
        wall = time.monotonic()
        for k, period in self.periods.items():
            if now + 1e-9 >= self._next[k]:
                self._next[k] = (math.floor(now / period + 1e-9) + 1) * period
                getattr(self, "_send_" + k)()
                if k == "heartbeat":
                    self._heartbeat_wall_s = wall
        # The relay watches the heartbeat on its (wall) clock, as it must on a real drone. When the
        # lockstep sim runs slower than real time, 1 Hz of simulated time is seconds of wall time
        # and the relay would call a healthy link lost: heartbeats also come at least at the
        # heartbeat rate of the wall clock.
        if wall - self._heartbeat_wall_s >= self.periods["heartbeat"]:
            self._heartbeat_wall_s = wall
            self._send_heartbeat()

    def _send_heartbeat(self) -> None:
        sm = self.sim.px4[self.index]
        base = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | ml.MAV_MODE_FLAG_STABILIZE_ENABLED
        if sm.armed:
            base |= px4.MAV_MODE_FLAG_SAFETY_ARMED
        state = ml.MAV_STATE_ACTIVE if sm.armed else ml.MAV_STATE_STANDBY
        self.conn.mav.heartbeat_send(
            ml.MAV_TYPE_QUADROTOR, ml.MAV_AUTOPILOT_PX4, base, sm.custom_mode, state
        )

    def _time_boot_ms(self) -> int:
        return round(self.sim.time_s * 1000.0)

    def _send_telemetry(self) -> None:
        s = self.sim.drone_state(self.index)
        q_est = self.sim.px4[self.index].estimated_q_enu_flu_xyzw(s.quat_xyzw)
        q_ned = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(q_est)
        w, x, y, z = q_ned
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        p, q, r = s.omega_body_rad_s[0], -s.omega_body_rad_s[1], -s.omega_body_rad_s[2]
        tb = self._time_boot_ms()
        mav = self.conn.mav
        mav.attitude_send(tb, roll, pitch, yaw, p, q, r)
        mav.attitude_quaternion_send(tb, w, x, y, z, p, q, r)
        pn, vn = frames.vector_enu_to_ned(s.position_m), frames.vector_enu_to_ned(s.velocity_m_s)
        mav.local_position_ned_send(tb, *pn, *vn)

    def _send_sys_status(self) -> None:
        v_mv = round(self.sim.cfg.battery_voltage_v * 1000.0)
        sensors = 0
        # PX4's pre-arm health bit (streams/SYS_STATUS): set while an arm would be accepted,
        # i.e. while the set-points stream (command_arm's one arming check)
        ready = self.sim.px4[self.index].stream_alive(self.sim.time_s)
        health = ml.MAV_SYS_STATUS_PREARM_CHECK if ready else 0
        self.conn.mav.sys_status_send(sensors, sensors, health, 0, v_mv, -1, 100, 0, 0, 0, 0, 0, 0)

    def close(self) -> None:
        self.conn.close()
