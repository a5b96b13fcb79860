"""The relay's core, without ROS: MAVLink link, PX4 offboard protocol, watchdog, validation.

Everything here is driven by explicit calls with an explicit monotonic time `now` [s], from one
thread (the node's executor): `on_command` when a command arrives, `tick` from a timer. There is
no receive thread; the link is polled without blocking.

Set-point policy (what reaches PX4):
- a valid command is converted and sent at once (latency), and re-sent by `tick` at
  setpoint_rate_hz while it is younger than command_timeout_s, so PX4 sees a steady stream;
- a command older than command_timeout_s is never sent again: the stream stops, PX4's own
  offboard-loss failsafe (COM_OF_LOSS_T, COM_OBL_RC_ACT) takes over, and the watchdog reports it;
- invalid commands (NaN, out of range, non-unit quaternion, other drone) are rejected with a
  reason and do not refresh the watchdog; a final guard refuses to encode any non-finite value.
"""

from __future__ import annotations

import math
import os
import struct
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import replace

# pymavlink picks MAVLink 1 or 2 when first imported; this relay speaks MAVLink 2 only.
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from fpr_common.stamp_window import time_boot_ms as stamp_time_boot_ms
from fpr_mavlink_bridge import frames, px4  # noqa: E402

# re-exported: the names below lived here, and the node, tools and tests import them from here
from fpr_mavlink_bridge.mavlink_link import (  # noqa: E402, F401
    SERIAL_REOPEN_FIRST_S,
    SERIAL_REOPEN_MAX_S,
    MavlinkLink,
)
from fpr_mavlink_bridge.px4_barrier import SetpointBarrier  # noqa: E402
from fpr_mavlink_bridge.px4_events import (  # noqa: E402
    MSG_ID_EVENT,
    EventCatalog,
    decode_event,
    frame_header,
)
from fpr_mavlink_bridge.px4_params import (  # noqa: E402, F401
    PX4_REQUIREMENTS,
    VISION_REQUIREMENTS,
    Px4Requirement,
    px4_param_problems,
)
from fpr_mavlink_bridge.relay_commands import (  # noqa: E402, F401
    _RESULT_NAMES,
    REASON_WAIT_S,
    CommandRequest,
    CommandTransactions,
)
from fpr_mavlink_bridge.relay_config import (  # noqa: E402, F401
    Command,
    CommandRejected,
    ConfigError,
    RelayConfig,
    Setpoint,
    _require_mavlink2,
    command_to_setpoint,
    parse_connection,
    read_signing_key,
    validate_command,
)
from fpr_mavlink_bridge.relay_status import (  # noqa: E402, F401
    LINK_DEGRADED,
    LINK_LOST,
    LINK_NAMES,
    LINK_OK,
    RelayHealth,
    RelayStatus,
    on_commanded_landing,
    relay_health,
)
from fpr_mavlink_bridge.thrust_curve import ThrustCurve  # noqa: E402
from fpr_mavlink_bridge.vision import (  # noqa: E402
    MAV_ESTIMATOR_TYPE_VISION,
    MAV_FRAME_BODY_FRD,
    MAV_FRAME_LOCAL_NED,
    TimeSync,
    odometry_from_pose,
)

mavlink = mavutil.mavlink

# SET_ATTITUDE_TARGET: fly attitude + thrust, ignore the three body rates.
ATTITUDE_THRUST_TYPE_MASK = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)


class RelayCore(CommandTransactions):
    """PX4 offboard protocol for one drone over one MavlinkLink. Single-threaded; see module doc."""

    def __init__(
        self,
        cfg: RelayConfig,
        curve: ThrustCurve,
        link: MavlinkLink,
        now: float,
        events: EventCatalog | None = None,
    ) -> None:
        cfg.validate()
        self.cfg = cfg
        self.curve = curve
        self.link = link
        self._t0 = now
        self._events: list[tuple[str, str]] = []
        # streaming
        self._streaming_enabled = False
        #: AUTO.LAND accepted through this relay since the last OFFBOARD request (the watchdog
        #: then stops a stream PX4 no longer uses: no failsafe, an INFO, not an ERROR)
        self._landing_commanded = False
        self._latest: Setpoint | None = None
        self._latest_received_s = -math.inf
        self._last_sent_s = -math.inf
        self._streaming = False
        self._stream_started_s = math.inf
        self.watchdog_trip_count = 0
        # a gap this long between two calls means the relay itself was not running (suspended,
        # starved of CPU): commands may be waiting in its queue, unread (see _update_streaming)
        self._stall_s = max(cfg.command_timeout_s / 2.0, 3.0 / cfg.setpoint_rate_hz)
        self._last_update_s = now
        self._grace_until_s = -math.inf
        self.stall_count = 0
        self.setpoints_sent = 0
        # called with a set-point's stamp [s] right after it was sent (the node's latency trace)
        self.on_setpoint_sent: Callable[[float], None] | None = None
        self._last_thrust_normalized = math.nan
        # commands
        self.rejected_command_count = 0
        self.last_rejection = ""
        #: the stamp of the last command forwarded [s] (on_commands: never one stamped before it)
        self._forwarded_stamp_s = -math.inf
        self._pending: dict[int, CommandRequest] = {}
        self.last_command_result = ""
        # autopilot state
        self._hb_received_s = -math.inf
        self._base_mode = 0
        self._custom_mode = 0
        self._q_enu_flu_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._local_position_enu_m = (math.nan,) * 3
        self._local_velocity_enu_m_s = (math.nan,) * 3
        self._local_position_s = -math.inf
        self._battery_voltage_v = math.nan
        self._battery_remaining = -1.0
        #: PX4's pre-arm checks pass (SYS_STATUS health MAV_SYS_STATUS_PREARM_CHECK)
        self._ready_to_arm = False
        self._link_state = LINK_LOST
        #: the serial device was lost and the autopilot not heard since (reopened or not)
        self._device_lost = False
        self._next_heartbeat_s = now
        self._loss_samples: deque[tuple[float, int, int]] = deque()
        # the autopilot's own sequence numbers (every message it sends, known to our dialect
        # or not): received, lost, last seen
        self.ap_received = 0
        self.ap_lost = 0
        self._ap_last_seq: int | None = None
        # PX4's reasons: events decoded with its metadata (empty catalog = ids only)
        self.events = events if events is not None else EventCatalog()
        self.autopilot_message = ""
        self._last_event_seq: int | None = None
        #: a refused request waiting for PX4's reasons: (request, result name, deadline [s])
        self._awaiting_reason: tuple[CommandRequest, str, float] | None = None
        self._reasons: list[str] = []
        #: PX4 parameters read (PARAM_VALUE), by name
        self.px4_params: dict[str, float] = {}
        # external vision: the clock of the vision stamps [ns] (the system clock; the node
        # gives /clock with timesync_clock "sim"), PX4's via TIMESYNC; 0 = not known yet
        self.clock_ns: Callable[[], int] = time.time_ns
        self.timesync = TimeSync()
        self._next_timesync_s = now
        self.vision_sent = 0
        self.vision_dropped = 0
        self.last_vision_problem = ""
        #: the set-point barrier (px4_barrier; None: off) and the stamps it reports [ns]
        self.barrier: SetpointBarrier | None = None
        self.barrier_reports: list[int] = []
        #: called with (exposure stamp [ns], time sent [ns]) after each ODOMETRY (benchmarks)
        self.on_vision_sent: Callable[[int, int], None] | None = None

    # --- events (the node logs them) --------------------------------------------------------
    def _event(self, level: str, text: str) -> None:
        self._events.append((level, text))

    def drain_events(self) -> list[tuple[str, str]]:
        """(level, text) pairs since the last call; level in {"info", "warn", "error"}."""
        ev, self._events = self._events, []
        return ev

    # --- streaming ----------------------------------------------------------------------------
    def set_streaming_enabled(self, enabled: bool, now: float) -> None:
        """Allow/forbid set-points (the node's active state). Disabling drops the latest command."""
        self._streaming_enabled = enabled
        if not enabled:
            self._latest = None
            self._latest_received_s = -math.inf
        self._update_streaming(now)

    def on_command(self, cmd: Command, now: float) -> bool:
        """Validate and cache a command; send it at once when streaming is enabled."""
        try:
            q = validate_command(cmd, self.cfg)
            sp = command_to_setpoint(q, cmd.thrust_n, self.curve, self._compensation_voltage())
            sp = replace(sp, stamp_s=cmd.stamp_s)
        except (CommandRejected, ValueError) as exc:
            self.reject_command(str(exc))
            return False
        self._latest = sp
        self._latest_received_s = now
        self._update_streaming(now)
        if self._streaming:
            self._send_setpoint(sp, now)
        return True

    def reject_command(self, why: str) -> None:
        """Count a command refused (here or by the node, e.g. on its stamp); it is never cached."""
        self.rejected_command_count += 1
        self.last_rejection = why
        self._event("warn", f"command rejected: {why}")

    def on_commands(
        self, judged: Sequence[tuple[Command, str]], now: float, new_time_base: bool = False
    ) -> bool:
        """A batch of commands taken from the node's queue, oldest first, each with the node's
        stamp check's rejection ("" when its stamp passed). The rejected are counted; of the
        others, the newest (by stamp) goes to on_command, unless it is stamped before the last
        command forwarded (stamp_out_of_order: a stranger's late copy, or the graph's own
        overtaken). A rejected command never moves that order; new_time_base (the node's stamp
        window re-anchored: a restarted simulator) resets it first. True when one was forwarded."""
        newest: Command | None = None
        for cmd, rejection in judged:
            if not rejection and not math.isfinite(cmd.stamp_s):
                rejection = f"stamp_not_finite: stamp {cmd.stamp_s} s cannot be ordered"
            if rejection:
                self.reject_command(rejection)
            elif newest is None or cmd.stamp_s >= newest.stamp_s:
                newest = cmd
        if new_time_base:
            self._forwarded_stamp_s = -math.inf
        if newest is None:
            return False
        if newest.stamp_s < self._forwarded_stamp_s:
            self.reject_command(
                f"stamp_out_of_order: stamp {newest.stamp_s:.6f} s is before the last "
                f"forwarded command's ({self._forwarded_stamp_s:.6f} s)"
            )
            return False
        if not self.on_command(newest, now):
            return False
        self._forwarded_stamp_s = newest.stamp_s
        return True

    def _compensation_voltage(self) -> float:
        return self._battery_voltage_v if self.curve.battery_compensation else math.nan

    def _fresh(self, now: float) -> bool:
        return (
            self._streaming_enabled
            and not self._device_lost
            and self._latest is not None
            and now - self._latest_received_s <= self.cfg.command_timeout_s
        )

    def _check_device(self, now: float) -> None:
        """A lost serial device stops the stream at once (reported, not streaming); tick
        reopens it with back-off, and the stream resumes on the autopilot's next HEARTBEAT."""
        if self.link.device_lost and not self._device_lost:
            self._device_lost = True
            self._event(
                "error",
                f"serial device lost ({self.link.last_io_error}): set-points stopped, link "
                f"LOST; reopening {self.link.connection} (back-off up to {SERIAL_REOPEN_MAX_S} s)",
            )

    def _update_streaming(self, now: float) -> None:
        self._check_device(now)
        gap = now - self._last_update_s
        self._last_update_s = now
        if gap > self._stall_s and self._streaming:
            # The relay was not running for `gap`: the executor runs its timers before the
            # command subscription, so judging now would trip the watchdog on commands that
            # are queued, unread. Hold the decision one set-point period (nothing is sent
            # meanwhile: tick sends fresh set-points only); a controller really gone trips it then.
            self.stall_count += 1
            self._grace_until_s = now + 1.0 / self.cfg.setpoint_rate_hz
            self._event(
                "warn",
                f"relay not running for {gap:.3f} s (process suspended or starved of CPU): "
                "queued commands are read before the watchdog decides",
            )
        fresh = self._fresh(now)
        if fresh and not self._streaming:
            self._streaming = True
            self._stream_started_s = now
            self._event("info", "streaming set-points to PX4")
        elif not fresh and self._streaming:
            if now < self._grace_until_s and self._streaming_enabled:
                return
            self._streaming = False
            self._stream_started_s = math.inf
            if self._device_lost:
                pass  # reported by _check_device; no watchdog trip
            elif self._streaming_enabled:
                self.watchdog_trip_count += 1
                age = now - self._latest_received_s
                why = (
                    f"watchdog: no fresh command for {age:.3f} s (> command_timeout_s = "
                    f"{self.cfg.command_timeout_s} s); stopped streaming"
                )
                if not px4.is_armed(self._base_mode):
                    # on the ground (e.g. after a landing's disarm): no failsafe to take over
                    self._event("info", f"{why} (PX4 disarmed)")
                elif on_commanded_landing(self._landing_commanded, self._offboard_active()):
                    # the director's landing stopped the controller after PX4 had left
                    # OFFBOARD; no failsafe is involved
                    self._event("info", f"{why} (PX4 in {self._mode_name()}, not OFFBOARD)")
                else:
                    self._event("error", f"{why}, PX4's offboard-loss failsafe takes over")
            else:
                self._event("info", "stopped streaming set-points (relay not active)")

    def _send_setpoint(self, sp: Setpoint, now: float) -> None:
        values = (*sp.q_ned_frd_wxyz, sp.thrust_normalized)
        # Last line of defence: nothing non-finite or out of range is ever encoded.
        if not all(math.isfinite(v) for v in values) or not 0.0 <= sp.thrust_normalized <= 1.0:
            self._event("error", f"refused to send a non-finite/out-of-range set-point {values}")
            return
        try:
            if self.cfg.setpoint_time_source == "command_stamp" and math.isfinite(sp.stamp_s):
                time_boot_ms = stamp_time_boot_ms(sp.stamp_s)
            else:
                time_boot_ms = self._time_boot_ms(now)
        except ValueError as exc:  # never wrapped: the autopilot would read another time
            self._event("error", f"refused to send a set-point: {exc}")
            return
        msg = self.link.conn.mav.set_attitude_target_encode(
            time_boot_ms,
            self.cfg.target_system,
            self.cfg.target_component,
            ATTITUDE_THRUST_TYPE_MASK,
            list(sp.q_ned_frd_wxyz),
            0.0,
            0.0,
            0.0,
            sp.thrust_normalized,
        )
        if self.link.send(msg):
            if self.on_setpoint_sent is not None:
                self.on_setpoint_sent(sp.stamp_s)
            self._last_sent_s = now
            self.setpoints_sent += 1
            self._last_thrust_normalized = sp.thrust_normalized

    def _time_boot_ms(self, now: float) -> int:
        return stamp_time_boot_ms(now - self._t0)

    # --- periodic work ------------------------------------------------------------------------
    def tick(self, now: float) -> None:
        """Poll the link, send heartbeat / set-point when due, run watchdog and retries."""
        if self.link.device_lost and self.link.reopen_if_due(now):
            self._event(
                "info",
                f"serial device {self.link.connection} reopened; set-points resume once the "
                "autopilot's HEARTBEAT arrives",
            )
        self.receive(now)
        if now >= self._next_heartbeat_s:
            self._send_heartbeat()
            period = 1.0 / self.cfg.heartbeat_rate_hz
            self._next_heartbeat_s += period
            if self._next_heartbeat_s < now:  # fell behind (suspended process): no burst
                self._next_heartbeat_s = now + period
        self._update_streaming(now)
        if self._streaming and self._latest is not None and self._fresh(now):
            # 1 ms slack so that a timer firing a hair early does not skip a period.
            if now - self._last_sent_s >= 1.0 / self.cfg.setpoint_rate_hz - 1e-3:
                self._send_setpoint(self._latest, now)
        if now >= self._next_timesync_s and (t_ns := self.clock_ns()) > 0:
            # 2 Hz until the first answer, then 1 Hz: keeps the offset fresh against drift
            # (a simulated clock not heard yet reads 0: nothing to sync to)
            self._next_timesync_s = now + (1.0 if self.timesync.synced else 0.5)
            self.link.send(self.link.conn.mav.timesync_encode(0, t_ns))
        self._run_transactions(now)
        self._finish_refusal(now)
        self._update_link(now)

    def receive(self, now: float) -> None:
        """Handle every message the autopilot has sent (tick's first half; the set-point barrier
        calls it alone while it waits for PX4's echo)."""
        for msg in self.link.poll():
            if not self.link.signed_if_signing(msg):
                continue
            try:
                self._count_sequence(msg)
                self._handle(msg, now)
            except Exception as exc:  # a malformed-but-valid-CRC packet must not stop the relay
                self._event("warn", f"ignored {msg.get_type()}: {exc!r}")

    # --- set-point barrier (px4_barrier) ------------------------------------------------------
    def send_barrier_marker(self, stamp_ns: int) -> None:
        """Right after the set-point of the command stamped `stamp_ns` [ns]: a TIMESYNC request
        PX4 answers once it holds that set-point (px4_barrier); the stamp goes to
        barrier_reports then."""
        self.link.send(self.link.conn.mav.timesync_encode(0, self.barrier.marker(stamp_ns)))

    def barrier_unsent(self, stamp_ns: int) -> None:
        """A command stamped `stamp_ns` [ns] sent PX4 nothing: reported at once, or with the
        marker still in flight."""
        r = self.barrier.unsent(stamp_ns)
        if r is not None:
            self.barrier_reports.append(r)

    def drain_barrier_reports(self) -> list[int]:
        """The command stamps [ns] PX4 holds, reported since the last call (oldest first)."""
        out, self.barrier_reports = self.barrier_reports, []
        return out

    def _count_sequence(self, msg) -> None:
        """Packet loss from the autopilot's own sequence: every message it sends counts, also
        those our dialect does not know (pymavlink skips those, so PX4's EVENTs looked lost); a
        late packet (one behind) is not a loss of 255."""
        if msg.get_msgId() < 0:  # MAVLink_unknown: read the raw frame's header
            head = frame_header(msg.get_msgbuf())
            if head is None:
                return
            seq, sysid, compid, _ = head
        else:
            seq, sysid, compid = msg.get_seq(), msg.get_srcSystem(), msg.get_srcComponent()
        if (sysid, compid) != (self.cfg.target_system, self.cfg.target_component):
            return
        self.ap_received += 1
        if self._ap_last_seq is not None:
            gap = (seq - self._ap_last_seq - 1) % 256
            if gap >= 128:  # behind the last one: reordered or duplicated, not lost
                self.ap_lost = max(self.ap_lost - 1, 0)
                return
            self.ap_lost += gap
        self._ap_last_seq = seq

    def _send_heartbeat(self) -> None:
        self.link.send(
            self.link.conn.mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        )

    def _from_autopilot(self, msg) -> bool:
        return (
            msg.get_srcSystem() == self.cfg.target_system
            and msg.get_srcComponent() == self.cfg.target_component
        )

    def _handle(self, msg, now: float) -> None:
        kind = msg.get_type()
        if msg.get_msgId() < 0:
            self._handle_unknown(msg)
            return
        if not self._from_autopilot(msg):
            return
        if kind == "HEARTBEAT":
            if msg.type in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
                return
            was_armed, was_mode = px4.is_armed(self._base_mode), self._mode_name()
            first = self._hb_received_s == -math.inf
            self._hb_received_s = now
            if self._device_lost and not self.link.device_lost:
                self._device_lost = False
                self._event("info", "the autopilot answers on the reopened serial device")
            self._base_mode, self._custom_mode = int(msg.base_mode), int(msg.custom_mode)
            if first:
                self._event("info", f"autopilot heartbeat: mode {self._mode_name()}")
            elif self._mode_name() != was_mode:
                self._event("info", f"PX4 mode {was_mode} -> {self._mode_name()}")
            if px4.is_armed(self._base_mode) != was_armed:
                self._event("info", "PX4 armed" if not was_armed else "PX4 disarmed")
        elif kind == "COMMAND_ACK":
            self._handle_ack(msg, now)
        elif kind == "ATTITUDE_QUATERNION":
            q_wxyz = (msg.q1, msg.q2, msg.q3, msg.q4)
            norm = math.sqrt(sum(v * v for v in q_wxyz))
            if all(math.isfinite(v) for v in q_wxyz) and abs(norm - 1.0) < 0.05:
                q_wxyz = tuple(v / norm for v in q_wxyz)
                self._q_enu_flu_xyzw = frames.q_ned_frd_wxyz_to_enu_flu_xyzw(q_wxyz)
        elif kind == "LOCAL_POSITION_NED":
            p_ned, v_ned = (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)
            if all(math.isfinite(c) for c in p_ned + v_ned):  # a NaN estimate is not kept
                self._local_position_enu_m = frames.vector_ned_to_enu(p_ned)
                self._local_velocity_enu_m_s = frames.vector_ned_to_enu(v_ned)
                self._local_position_s = now
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:  # PX4 syncing to us: answer with our time (tc1 > 0, PX4's rule)
                if (t_ns := self.clock_ns()) > 0:
                    self.link.send(self.link.conn.mav.timesync_encode(t_ns, msg.ts1))
            elif self.barrier is not None and self.barrier.is_marker(int(msg.ts1)):
                r = self.barrier.on_echo(int(msg.ts1))  # our marker: PX4 holds the set-point
                if r is not None:
                    self.barrier_reports.append(r)
            else:
                self.timesync.on_reply(int(msg.tc1), int(msg.ts1), self.clock_ns())
        elif kind == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else str(msg.param_id)
            value = float(msg.param_value)
            if msg.param_type in (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32):
                # PX4 sends integers byte-wise in the float field
                value = float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
            self.px4_params[name.rstrip(chr(0))] = value
        elif kind == "SYS_STATUS":
            mv = int(msg.voltage_battery)
            self._battery_voltage_v = math.nan if mv in (0, 0xFFFF) else mv / 1000.0
            rem = int(msg.battery_remaining)
            self._battery_remaining = -1.0 if rem < 0 else min(rem, 100) / 100.0
            # PX4 sets this health bit when it can arm in its current mode (streams/SYS_STATUS:
            # health_report.can_arm_mode_flags for its nav_state)
            health = int(msg.onboard_control_sensors_health)
            self._ready_to_arm = bool(health & mavlink.MAV_SYS_STATUS_PREARM_CHECK)
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else str(msg.text)
            self._autopilot_says(int(msg.severity), text.rstrip(chr(0)).strip(), False)

    def _handle_unknown(self, msg) -> None:
        """PX4's EVENT (not in the pinned dialect): decode, log, keep as a reason."""
        frame = bytes(msg.get_msgbuf())
        head = frame_header(frame)
        if head is None or head[1:3] != (self.cfg.target_system, self.cfg.target_component):
            return
        if head[3] != MSG_ID_EVENT:
            return
        ev = decode_event(frame)
        if ev is None or ev.sequence == self._last_event_seq:
            return
        self._last_event_seq = ev.sequence
        if ev.level > 6:
            return
        self._autopilot_says(ev.level, self.events.text(ev), self.events.is_reason(ev))

    def _autopilot_says(self, severity: int, text: str, reason: bool) -> None:
        """Log what PX4 said (MAV_SEVERITY); warnings and errors go to DroneStatus."""
        level = "error" if severity <= 3 else "warn" if severity == 4 else "info"
        self._event(level, f"PX4: {text}")
        if severity <= 4:
            self.autopilot_message = text
        if reason or severity <= 3:
            self._reasons.append(text)
            del self._reasons[:-8]

    def on_vision_pose(
        self,
        p_enu_m: Sequence[float],
        q_enu_flu_xyzw: Sequence[float],
        stamp_ns: int,
        position_std_m: float = 0.01,
        attitude_std_rad: float = 0.02,
    ) -> bool:
        """Forward one MOCAP pose (world ENU / body FLU, exposure stamp [ns] on our clock) to
        PX4 as ODOMETRY (PX4 maps the stamp to its time through TIMESYNC). False (counted)
        before TIMESYNC or on a bad pose."""
        try:
            if not self.timesync.synced:
                raise ValueError("no TIMESYNC answer from PX4 yet")
            odo = odometry_from_pose(
                p_enu_m,
                q_enu_flu_xyzw,
                stamp_ns // 1000,  # PX4 converts to its time (see vision.py)
                position_std_m,
                attitude_std_rad,
            )
        except ValueError as exc:
            self.vision_dropped += 1
            self.last_vision_problem = str(exc)
            return False
        nan = float("nan")
        msg = self.link.conn.mav.odometry_encode(
            odo.time_usec,
            MAV_FRAME_LOCAL_NED,
            MAV_FRAME_BODY_FRD,
            *odo.p_ned_m,
            list(odo.q_ned_frd_wxyz),
            nan,
            nan,
            nan,
            nan,
            nan,
            nan,
            list(odo.pose_covariance),
            [nan] + [0.0] * 20,  # velocity unknown
            0,
            MAV_ESTIMATOR_TYPE_VISION,
            100,
        )
        if not self.link.send(msg):
            return False
        self.vision_sent += 1
        if self.on_vision_sent is not None:
            self.on_vision_sent(stamp_ns, self.clock_ns())
        return True

    def request_params(self, names) -> None:
        """PARAM_REQUEST_READ each name; the answers land in px4_params."""
        for n in names:
            self.link.send(
                self.link.conn.mav.param_request_read_encode(
                    self.cfg.target_system, self.cfg.target_component, n.encode(), -1
                )
            )

    def set_param(self, req: Px4Requirement) -> None:
        """PARAM_SET to the wanted value (PX4 answers with PARAM_VALUE)."""
        self.px4_params.pop(req.name, None)
        if req.is_int:
            value = struct.unpack("<f", struct.pack("<i", int(req.wanted)))[0]
            ptype = mavlink.MAV_PARAM_TYPE_INT32
        else:
            value, ptype = float(req.wanted), mavlink.MAV_PARAM_TYPE_REAL32
        self.link.send(
            self.link.conn.mav.param_set_encode(
                self.cfg.target_system, self.cfg.target_component, req.name.encode(), value, ptype
            )
        )

    def _mode_name(self) -> str:
        if self._hb_received_s == -math.inf:
            return "NO_HEARTBEAT"
        return px4.mode_name(self._base_mode, self._custom_mode)

    # --- link health --------------------------------------------------------------------------
    def heartbeat_age_s(self, now: float) -> float:
        return now - self._hb_received_s

    def packet_loss_percent(self, now: float) -> float:
        """Loss from sequence numbers over the last ~5 s [%]."""
        samples = self._loss_samples
        if not samples or now - samples[-1][0] >= 0.25:
            samples.append((now, self.ap_received, self.ap_lost))
        while len(samples) > 2 and now - samples[1][0] > 5.0:
            samples.popleft()
        _, c0, l0 = samples[0]
        dc, dl = self.ap_received - c0, self.ap_lost - l0
        return 100.0 * dl / (dc + dl) if dc + dl > 0 else 0.0

    def _update_link(self, now: float) -> None:
        age = self.heartbeat_age_s(now)
        if self._device_lost or age > self.cfg.link_lost_after_s:
            state = LINK_LOST
        elif age > self.cfg.link_degraded_after_s or self.packet_loss_percent(now) > 10.0:
            state = LINK_DEGRADED
        else:
            state = LINK_OK
        if state != self._link_state:
            level = "info" if state == LINK_OK else "warn" if state == LINK_DEGRADED else "error"
            why = (
                "serial device lost"
                if self._device_lost
                else "never heard from the autopilot"
                if self._hb_received_s == -math.inf
                else f"last autopilot heartbeat {age:.2f} s ago"
            )
            self._event(
                level,
                f"link {LINK_NAMES[self._link_state]} -> {LINK_NAMES[state]} ({why}, "
                f"sys {self.cfg.target_system} comp {self.cfg.target_component} on "
                f"{self.link.connection})",
            )
            self._link_state = state

    # --- status -------------------------------------------------------------------------------
    def _offboard_active(self) -> bool:
        """PX4's last HEARTBEAT reported OFFBOARD (False before the first one)."""
        return self._hb_received_s > -math.inf and px4.is_offboard(
            self._base_mode, self._custom_mode
        )

    def status(self, now: float) -> RelayStatus:
        """Everything DroneStatus and the diagnostics report."""
        self._update_streaming(now)
        return RelayStatus(
            armed=px4.is_armed(self._base_mode),
            flight_mode=self._mode_name(),
            px4_custom_mode=self._custom_mode,
            offboard_active=self._offboard_active(),
            ready_to_arm=self._ready_to_arm,
            q_enu_flu_xyzw=self._q_enu_flu_xyzw,
            local_position_enu_m=self._local_position_enu_m,
            local_velocity_enu_m_s=self._local_velocity_enu_m_s,
            local_position_age_s=now - self._local_position_s,
            battery_voltage_v=self._battery_voltage_v,
            battery_remaining=self._battery_remaining,
            link=self._link_state,
            heartbeat_age_s=self.heartbeat_age_s(now),
            packet_loss_percent=self.packet_loss_percent(now),
            signature_rejected_count=self.link.signature_rejected_count,
            last_command_age_s=now - self._latest_received_s
            if self._latest is not None
            else math.inf,
            streaming=self._streaming,
            last_thrust_normalized=self._last_thrust_normalized,
            rejected_command_count=self.rejected_command_count,
            bad_data_count=self.link.bad_data_count,
            truncated_frame_count=self.link.truncated_frame_count,
            io_error_count=self.link.io_error_count,
            last_bad_data_reason=self.link.last_bad_data_reason,
            last_rejection=self.last_rejection,
            watchdog_trip_count=self.watchdog_trip_count,
            stall_count=self.stall_count,
            setpoints_sent=self.setpoints_sent,
            last_command_result=self.last_command_result,
            pending_commands=tuple(r.name for r in self._pending.values()),
            streaming_enabled=self._streaming_enabled,
            landing_commanded=self._landing_commanded,
            device_lost=self._device_lost,
            device_reopen_count=self.link.reopen_count,
            last_io_error=self.link.last_io_error,
            autopilot_message=self.autopilot_message,
            vision_sent=self.vision_sent,
            vision_dropped=self.vision_dropped,
            last_vision_problem=self.last_vision_problem,
            timesync_rtt_ms=self.timesync.rtt_ns / 1e6,
        )

    def close(self) -> None:
        """Fail pending requests and close the link."""
        for req in list(self._pending.values()):
            req.finish(False, f"{req.name}: relay shutting down")
        self._pending.clear()
        self.link.close()
