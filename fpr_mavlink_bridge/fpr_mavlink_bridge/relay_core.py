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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

# pymavlink picks MAVLink 1 or 2 when first imported; this relay speaks MAVLink 2 only.
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from fpr_common.stamp_window import time_boot_ms as stamp_time_boot_ms
from fpr_mavlink_bridge import frames, px4  # noqa: E402
from fpr_mavlink_bridge.px4_events import (  # noqa: E402
    MSG_ID_EVENT,
    EventCatalog,
    decode_event,
    frame_header,
    signature_ok,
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

#: how long a refused request waits for PX4's EVENTs saying why [s] (they came within 10 ms of
#: the COMMAND_ACK on PX4 SITL)
REASON_WAIT_S = 0.3

LINK_OK = 0
LINK_DEGRADED = 1
LINK_LOST = 2
LINK_NAMES = {LINK_OK: "OK", LINK_DEGRADED: "DEGRADED", LINK_LOST: "LOST"}

# a lost serial device (USB adapter unplugged) is reopened after this delay [s], doubled after
# each failed attempt up to the maximum: quick after a glitch, no busy loop when it stays away
SERIAL_REOPEN_FIRST_S = 0.1
SERIAL_REOPEN_MAX_S = 2.0

_RESULT_NAMES = {
    getattr(mavlink, n): n[len("MAV_RESULT_") :]
    for n in dir(mavlink)
    if n.startswith("MAV_RESULT_") and n != "MAV_RESULT_ENUM_END"
}


@dataclass(frozen=True)
class Px4Requirement:
    """A PX4 parameter a flying FPR depends on: the value set when allowed, the test, why."""

    name: str
    wanted: float
    is_int: bool
    ok: Callable[[float], bool]
    why: str


#: Measured on PX4 SITL (v1.17.0-alpha1, docs/px4.md): with the defaults an offboard loss
#: switches to Position mode, which without RC descends blind, after holding COM_FAIL_ACT_T.
PX4_REQUIREMENTS: tuple[Px4Requirement, ...] = (
    Px4Requirement(
        "COM_OBL_RC_ACT", 4, True, lambda v: int(v) == 4, "offboard loss -> AUTO.LAND (4)"
    ),
    Px4Requirement(
        "COM_FAIL_ACT_T", 0.0, False, lambda v: v == 0.0, "failsafe acts at once (0 s), no hold"
    ),
    Px4Requirement(
        "COM_OF_LOSS_T",
        1.0,
        False,
        lambda v: 0.0 < v <= 1.0,
        "offboard loss detected within 1 s of the last set-point",
    ),
    Px4Requirement(
        "COM_DISARM_PRFLT",
        10.0,
        False,
        lambda v: v >= 10.0,
        ">= 10 s from arming to take-off before PX4 disarms (the director's bring-up)",
    ),
)


#: with external vision on (the relay forwards the MOCAP pose): EKF2 fuses its position and yaw
#: (EKF2_EV_CTRL bits 0 horizontal position, 1 vertical position, 3 yaw) and takes its height
#: reference from it (EKF2_HGT_REF 3 = vision)
VISION_REQUIREMENTS: tuple[Px4Requirement, ...] = (
    Px4Requirement(
        "EKF2_EV_CTRL", 11, True, lambda v: int(v) & 11 == 11, "fuse vision position and yaw"
    ),
    Px4Requirement("EKF2_HGT_REF", 3, True, lambda v: int(v) == 3, "height from vision"),
)


def px4_param_problems(values: dict[str, float], reqs=PX4_REQUIREMENTS) -> list[str]:
    """One line per requirement not met: name, value (or unread), value needed, why."""
    out = []
    for r in reqs:
        v = values.get(r.name)
        if v is None:
            out.append(f"{r.name}: not read from PX4 (needed {r.wanted:g}: {r.why})")
        elif not r.ok(v):
            out.append(f"{r.name} = {v:g}, needed {r.wanted:g} ({r.why})")
    return out


class ConfigError(ValueError):
    """A relay parameter is invalid; the message starts with the parameter's name."""


class CommandRejected(ValueError):
    """A command was not flown; the message says why."""


def _require_mavlink2() -> None:
    if mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        raise ConfigError(
            "pymavlink was imported before MAVLINK20=1 was set and speaks MAVLink "
            f"{mavlink.WIRE_PROTOCOL_VERSION}; set MAVLINK20=1 in the environment"
        )


# --- configuration ------------------------------------------------------------------------------
@dataclass(frozen=True)
class RelayConfig:
    """Relay settings (names = the node's parameter names). Times [s], rates [Hz], thrust [N]."""

    drone_index: int = 0
    drone_name: str = "drone1"
    target_system: int = 1
    target_component: int = 1
    command_timeout_s: float = 0.1
    setpoint_rate_hz: float = 50.0
    heartbeat_rate_hz: float = 2.0
    ack_timeout_s: float = 0.5
    max_retries: int = 3
    link_degraded_after_s: float = 1.5
    link_lost_after_s: float = 3.0
    offboard_min_stream_s: float = 1.0
    max_command_thrust_n: float = 40.0
    quaternion_norm_tolerance: float = 0.01
    # SET_ATTITUDE_TARGET.time_boot_ms: "relay" = ms since the relay started (PX4 ignores it);
    # "command_stamp" = the command's header stamp in ms, which a lockstep simulation uses to
    # know which control period a set-point belongs to (sim time starts at 0 = "boot").
    setpoint_time_source: str = "relay"

    def validate(self) -> None:
        """Raise ConfigError naming the first bad parameter (cross-checks included)."""

        def need(ok: bool, name: str, why: str) -> None:
            if not ok:
                raise ConfigError(f"{name} = {getattr(self, name)!r}: {why}")

        def finite_pos(name: str) -> None:
            v = getattr(self, name)
            need(isinstance(v, int | float) and math.isfinite(v) and v > 0, name, "must be > 0")

        need(0 <= self.drone_index <= 254, "drone_index", "must be in [0, 254]")
        need(bool(self.drone_name), "drone_name", "must not be empty")
        need(1 <= self.target_system <= 255, "target_system", "must be in [1, 255]")
        need(0 <= self.target_component <= 255, "target_component", "must be in [0, 255]")
        for name in (
            "command_timeout_s",
            "setpoint_rate_hz",
            "heartbeat_rate_hz",
            "ack_timeout_s",
            "link_degraded_after_s",
            "link_lost_after_s",
            "max_command_thrust_n",
            "quaternion_norm_tolerance",
        ):
            finite_pos(name)
        need(self.heartbeat_rate_hz >= 2.0, "heartbeat_rate_hz", "PX4 wants >= 2 Hz")
        # PX4 leaves OFFBOARD when set-points arrive at < 2 Hz.
        need(self.setpoint_rate_hz > 2.0, "setpoint_rate_hz", "PX4 needs > 2 Hz")
        need(
            self.command_timeout_s >= 1.0 / self.setpoint_rate_hz,
            "command_timeout_s",
            f"shorter than one set-point period (1/{self.setpoint_rate_hz} s)",
        )
        need(0 <= self.max_retries <= 20, "max_retries", "must be in [0, 20]")
        need(
            self.link_lost_after_s > self.link_degraded_after_s,
            "link_lost_after_s",
            "must be larger than link_degraded_after_s",
        )
        need(
            math.isfinite(self.offboard_min_stream_s) and self.offboard_min_stream_s >= 0,
            "offboard_min_stream_s",
            "must be >= 0",
        )
        need(self.quaternion_norm_tolerance < 0.5, "quaternion_norm_tolerance", "must be < 0.5")
        need(
            self.setpoint_time_source in ("relay", "command_stamp"),
            "setpoint_time_source",
            'must be "relay" or "command_stamp"',
        )


def read_signing_key(path: str | Path) -> bytes:
    """32-byte MAVLink 2 signing key from a file: 32 raw bytes, or 64 hex digits (text)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"signing_key_file = {str(p)!r}: cannot read: {exc}") from None
    if len(raw) == 32:
        return raw
    text = raw.decode("ascii", errors="replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise ConfigError(
        f"signing_key_file = {str(p)!r}: expected 32 raw bytes or 64 hex digits, "
        f"got {len(raw)} bytes"
    )


def parse_connection(connection: str) -> tuple[str, int | None]:
    """Connection string -> (pymavlink device, serial baud or None).

    "/dev/ttyAMA0:921600" -> ("/dev/ttyAMA0", 921600); "udpin:0.0.0.0:14540",
    "udpout:127.0.0.1:14580", "tcp:host:port" pass through to pymavlink unchanged.
    """
    c = connection.strip()
    if not c:
        raise ConfigError(
            "connection = '': empty (e.g. 'udpin:0.0.0.0:14540', '/dev/ttyAMA0:921600')"
        )
    for prefix in ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:"):
        if c.startswith(prefix):
            host_port = c[len(prefix) :]
            host, _, port = host_port.rpartition(":")
            if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
                raise ConfigError(f"connection = {c!r}: expected {prefix}<host>:<port>")
            return c, None
    # a device path: /dev/ttyAMA0, a udev name (/dev/serial/by-id/...), any symlink to one
    if c.startswith("/") or c.upper().startswith("COM"):
        dev, sep, baud = c.rpartition(":")
        if sep and baud.isdigit():
            return dev, int(baud)
        raise ConfigError(f"connection = {c!r}: serial ports need a baud rate, e.g. {c}:921600")
    raise ConfigError(
        f"connection = {c!r}: not understood; use udpin:/udpout:<host>:<port> or <device>:<baud>"
    )


# --- commands -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Command:
    """A DroneCommand as plain numbers: thrust [N] along body +z, attitude ENU/FLU (x, y, z, w)."""

    drone_index: int
    drone_name: str
    thrust_n: float
    q_enu_flu_xyzw: tuple[float, float, float, float]
    mode: int = 0
    stamp_s: float = math.nan  # header stamp of the command [s] (the state it was computed for)


def validate_command(cmd: Command, cfg: RelayConfig) -> tuple[float, float, float, float]:
    """Check a command for this drone; returns the attitude normalized. Raises CommandRejected."""
    if cmd.drone_index != cfg.drone_index:
        raise CommandRejected(
            f"command is for drone_index {cmd.drone_index}, this relay flies {cfg.drone_index}"
        )
    if cmd.drone_name and cmd.drone_name != cfg.drone_name:
        raise CommandRejected(
            f"command is for drone_name {cmd.drone_name!r}, this relay flies {cfg.drone_name!r}"
        )
    t = cmd.thrust_n
    if not math.isfinite(t):
        raise CommandRejected(f"thrust_n is {t} (not finite)")
    if t < 0.0:
        raise CommandRejected(f"thrust_n = {t:.3f} N is negative")
    if t > cfg.max_command_thrust_n:
        raise CommandRejected(
            f"thrust_n = {t:.3f} N exceeds max_command_thrust_n = {cfg.max_command_thrust_n} N"
        )
    q = cmd.q_enu_flu_xyzw
    if len(q) != 4 or not all(math.isfinite(v) for v in q):
        raise CommandRejected(f"attitude {tuple(q)} has a non-finite component")
    norm = math.sqrt(sum(v * v for v in q))
    if abs(norm - 1.0) > cfg.quaternion_norm_tolerance:
        raise CommandRejected(
            f"attitude is not a unit quaternion: |q| = {norm:.4f} "
            f"(tolerance {cfg.quaternion_norm_tolerance})"
        )
    return (q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm)


@dataclass(frozen=True)
class Setpoint:
    """What goes into SET_ATTITUDE_TARGET: NED/FRD attitude (w, x, y, z), normalized thrust."""

    q_ned_frd_wxyz: tuple[float, float, float, float]
    thrust_normalized: float
    saturated: bool
    stamp_s: float = math.nan  # the command's stamp [s], for setpoint_time_source=command_stamp


def command_to_setpoint(
    q_enu_flu_xyzw: Sequence[float],
    thrust_n: float,
    curve: ThrustCurve,
    battery_voltage_v: float = math.nan,
) -> Setpoint:
    """Convert a validated command to PX4's frames and normalized thrust (clamped to [0, 1])."""
    u, saturated = curve.normalized_from_newtons(thrust_n, battery_voltage_v)
    return Setpoint(frames.q_enu_flu_xyzw_to_ned_frd_wxyz(q_enu_flu_xyzw), u, saturated)


# --- the MAVLink link -------------------------------------------------------------------------
class MavlinkLink:
    """A pymavlink connection polled without blocking, with counters for what went wrong.

    Robust parsing is on, so garbage becomes BAD_DATA (counted) instead of an exception. On UDP a
    datagram holds whole frames, so bytes left over after parsing one datagram are a truncated
    frame: they are dropped instead of being glued to the next datagram (which would corrupt
    valid packets behind it).
    """

    def __init__(
        self,
        connection: str,
        source_system: int,
        source_component: int,
        signing_key: bytes | None = None,
    ) -> None:
        _require_mavlink2()
        device, baud = parse_connection(connection)
        kwargs = {"baud": baud} if baud is not None else {}
        try:
            self.conn = mavutil.mavlink_connection(
                device,
                source_system=source_system,
                source_component=source_component,
                robust_parsing=True,
                **kwargs,
            )
        except Exception as exc:  # pymavlink raises OSError, SerialException, ValueError...
            raise ConfigError(f"connection = {connection!r}: cannot open: {exc}") from None
        self.conn.mav.robust_parsing = True
        self.connection = connection
        self.is_udp = isinstance(self.conn, mavutil.mavudp)
        self.signing = signing_key is not None
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ConfigError("signing_key_file: key must be 32 bytes")
            # A callback that refuses everything makes pymavlink count unsigned and badly signed
            # packets in signing.reject_count instead of dropping them silently.
            self.conn.setup_signing(
                signing_key, sign_outgoing=True, allow_unsigned_callback=lambda _mav, _id: False
            )
        self.unknown_signature_rejected = 0
        self.bad_data_count = 0
        self.last_bad_data_reason = ""
        self.truncated_frame_count = 0
        self.io_error_count = 0
        self.last_io_error = ""
        self.messages_received = 0
        self.messages_sent = 0
        # serial only: the device failed (read/write error), its port is closed and reopened
        # by reopen_if_due; nothing is read or written meanwhile
        self.is_serial = isinstance(self.conn, mavutil.mavserial)
        self.device_lost = False
        self.reopen_count = 0
        self.reopen_attempt_count = 0
        self._reopen_delay_s = SERIAL_REOPEN_FIRST_S
        self._next_reopen_s: float | None = None

    @property
    def signature_rejected_count(self) -> int:
        """Packets dropped for a missing or wrong signature (0 when signing is off)."""
        if not self.signing:
            return 0
        return int(self.conn.mav.signing.reject_count) + self.unknown_signature_rejected

    def signed_if_signing(self, msg) -> bool:
        """On a signed link, whether a message outside the dialect (pymavlink checks none:
        PX4's EVENT) is validly signed; it is dropped and counted otherwise."""
        if not self.signing or msg.get_msgId() >= 0:
            return True
        if signature_ok(msg.get_msgbuf(), self.conn.mav.signing.secret_key):
            return True
        self.unknown_signature_rejected += 1
        return False

    @property
    def mav_count(self) -> int:
        return int(self.conn.mav_count)

    @property
    def mav_loss(self) -> int:
        return int(self.conn.mav_loss)

    def poll(self, max_datagrams: int = 256) -> list:
        """Read what is waiting (bounded), return the valid messages."""
        out = []
        mav = self.conn.mav
        for _ in range(max_datagrams):
            if self.device_lost:
                break
            try:
                data = self.conn.recv(4096)
            except OSError as exc:
                self.io_error_count += 1
                self.last_io_error = f"receive failed: {exc}"
                self._device_failed()
                break
            if not data:
                break
            try:
                msgs = mav.parse_buffer(data) or []
            except Exception as exc:  # robust parsing should prevent this; never crash on input
                msgs = []
                self.bad_data_count += 1
                self.last_bad_data_reason = f"parser error: {exc}"
                self._reset_parser()
            if self.is_udp and mav.buf_len() > 0:
                self.truncated_frame_count += 1
                self._reset_parser()
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    self.bad_data_count += 1
                    self.last_bad_data_reason = str(getattr(m, "reason", "bad data"))
                    continue
                self.conn.post_message(m)
                self.messages_received += 1
                out.append(m)
        return out

    def _reset_parser(self) -> None:
        mav = self.conn.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavutil.mavlink.HEADER_LEN_V1 + 2

    def send(self, msg) -> bool:
        """Encode and write one message; False (and counted) if the OS refused it, False while a
        serial device is lost."""
        if self.device_lost:
            return False
        try:
            self.conn.mav.send(msg)
        except OSError as exc:
            self.io_error_count += 1
            self.last_io_error = f"send failed: {exc}"
            self._device_failed()
            return False
        if self.is_serial and self.conn.portdead:  # pymavlink's write swallows the error
            self.io_error_count += 1
            self.last_io_error = f"send failed: device {self.conn.device} is dead"
            self._device_failed()
            return False
        self.messages_sent += 1
        return True

    def _device_failed(self) -> None:
        """A serial device that errs is gone (unplugged) until reopened: close it, so that the
        kernel can hand the same name to the adapter when it comes back."""
        if not self.is_serial or self.device_lost:
            return
        self.device_lost = True
        self._reopen_delay_s = SERIAL_REOPEN_FIRST_S
        self._next_reopen_s = None
        try:
            self.conn.port.close()
        except Exception:
            pass

    def reopen_if_due(self, now: float) -> bool:
        """Try to reopen a lost serial device when its back-off delay has passed (delays
        SERIAL_REOPEN_FIRST_S doubling to SERIAL_REOPEN_MAX_S); True when it was reopened."""
        if not self.device_lost:
            return False
        if self._next_reopen_s is None:
            self._next_reopen_s = now + self._reopen_delay_s
        if now < self._next_reopen_s:
            return False
        import serial  # pyserial, as pymavlink's mavserial opens it

        self.reopen_attempt_count += 1
        try:
            port = serial.Serial(
                self.conn.device, self.conn.baud, timeout=0, dsrdtr=False, rtscts=False
            )
        except (OSError, ValueError) as exc:
            self.last_io_error = f"reopen of {self.conn.device} failed: {exc}"
            self._reopen_delay_s = min(2.0 * self._reopen_delay_s, SERIAL_REOPEN_MAX_S)
            self._next_reopen_s = now + self._reopen_delay_s
            return False
        self.conn.port, self.conn.fd, self.conn.portdead = port, port.fileno(), False
        self._reset_parser()
        self.device_lost = False
        self.reopen_count += 1
        return True

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:
            pass


# --- command transactions (COMMAND_LONG / COMMAND_ACK) -----------------------------------------
@dataclass
class CommandRequest:
    """One COMMAND_LONG exchange with bounded retries; `done`, `success`, `message`: the result."""

    name: str
    command: int
    params: tuple[float, float, float, float, float, float, float]
    attempts: int = 0
    last_sent_s: float = -math.inf
    done: bool = False
    success: bool = False
    message: str = ""
    result: int | None = None
    callbacks: list[Callable[[CommandRequest], None]] = field(default_factory=list)

    def add_done_callback(self, cb: Callable[[CommandRequest], None]) -> None:
        """Call cb(request) when done (at once if it already is)."""
        if self.done:
            cb(self)
        else:
            self.callbacks.append(cb)

    def finish(self, success: bool, message: str, result: int | None = None) -> None:
        if self.done:
            return
        self.done, self.success, self.message, self.result = True, success, message, result
        for cb in self.callbacks:
            cb(self)
        self.callbacks.clear()


# --- status -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RelayStatus:
    """Snapshot for DroneStatus. Attitude ENU/FLU (x, y, z, w), zeros when not yet received."""

    armed: bool
    flight_mode: str
    px4_custom_mode: int
    offboard_active: bool
    q_enu_flu_xyzw: tuple[float, float, float, float]
    #: the autopilot's LOCAL_POSITION_NED in ENU [m, m/s] (NaN before the first one) and its
    #: age [s] (inf before)
    local_position_enu_m: tuple[float, float, float]
    local_velocity_enu_m_s: tuple[float, float, float]
    local_position_age_s: float
    battery_voltage_v: float
    battery_remaining: float
    link: int
    heartbeat_age_s: float
    packet_loss_percent: float
    signature_rejected_count: int
    last_command_age_s: float
    streaming: bool
    last_thrust_normalized: float
    rejected_command_count: int
    # for diagnostics
    bad_data_count: int
    truncated_frame_count: int
    io_error_count: int
    last_bad_data_reason: str
    last_rejection: str
    watchdog_trip_count: int
    stall_count: int  # times the relay found it had not been running (see _update_streaming)
    setpoints_sent: int
    last_command_result: str
    pending_commands: tuple[str, ...]
    streaming_enabled: bool
    #: AUTO.LAND accepted through this relay since the last OFFBOARD request
    landing_commanded: bool = False
    #: serial only: the device is lost (or reopened, the autopilot not heard since); reopens
    device_lost: bool = False
    device_reopen_count: int = 0
    last_io_error: str = ""
    #: PX4's last warning or error (its EVENT or STATUSTEXT text), "" before any
    autopilot_message: str = ""
    #: external vision: ODOMETRY sent, poses not sent (and why), TIMESYNC round trip [ms]
    vision_sent: int = 0
    vision_dropped: int = 0
    last_vision_problem: str = ""
    timesync_rtt_ms: float = -1.0

    @property
    def on_commanded_landing(self) -> bool:
        """See :func:`on_commanded_landing`."""
        return on_commanded_landing(self.landing_commanded, self.offboard_active)


def on_commanded_landing(landing_commanded: bool, offboard_active: bool) -> bool:
    """PX4 left OFFBOARD for an AUTO.LAND commanded through this relay: it flies without
    set-points, so a stopped stream is no failsafe (the watchdog's and the diagnostics' rule)."""
    return landing_commanded and not offboard_active


class RelayHealth(NamedTuple):
    """The relay's /diagnostics verdict (relay_health): level and one-line message."""

    level: str  # "ok" | "warn" | "error"
    message: str


def relay_health(st: RelayStatus, active: bool) -> RelayHealth:
    """Classify a status for /diagnostics: ERROR on a lost link or a watchdog trip (set-points
    stopped while active, unless PX4 lands on a commanded AUTO.LAND), WARN on a degraded link,
    on waiting for commands, on rejected commands or bad signatures; else OK."""
    errors, warns = [], []
    if st.device_lost:
        errors.append("serial device lost, reopening")
    if st.link == LINK_LOST:
        errors.append("autopilot link lost")
    elif st.link == LINK_DEGRADED:
        warns.append("autopilot link degraded")
    # a disarmed drone has no failsafe to fall into: PX4 reports OFFBOARD again after a
    # landing's disarm (measured on PX4 SITL), which is the end of a flight, not an error
    if active and not st.streaming and not st.on_commanded_landing and st.armed:
        if st.watchdog_trip_count > 0:
            errors.append("watchdog: no fresh command, set-points stopped")
        else:
            warns.append("waiting for commands")
    if st.rejected_command_count:
        warns.append(f"{st.rejected_command_count} commands rejected")
    if st.signature_rejected_count:
        warns.append(f"{st.signature_rejected_count} packets with bad signature")
    if errors or warns:
        return RelayHealth("error" if errors else "warn", "; ".join(errors + warns))
    if st.streaming:
        return RelayHealth("ok", "streaming")
    if st.on_commanded_landing:
        return RelayHealth("ok", f"landing ({st.flight_mode}, commanded)")
    if active:
        return RelayHealth("ok", "idle (disarmed)")
    return RelayHealth("ok", "idle (not active)")


class RelayCore:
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
        # external vision: our clock for stamps (ROS time on wall clock), PX4's via TIMESYNC
        self.clock_ns: Callable[[], int] = time.time_ns
        self.timesync = TimeSync()
        self._next_timesync_s = now
        self.vision_sent = 0
        self.vision_dropped = 0
        self.last_vision_problem = ""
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
        for msg in self.link.poll():
            if not self.link.signed_if_signing(msg):
                continue
            try:
                self._count_sequence(msg)
                self._handle(msg, now)
            except Exception as exc:  # a malformed-but-valid-CRC packet must not stop the relay
                self._event("warn", f"ignored {msg.get_type()}: {exc!r}")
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
        if now >= self._next_timesync_s:
            # 2 Hz until the first answer, then 1 Hz: keeps the offset fresh against drift
            self._next_timesync_s = now + (1.0 if self.timesync.synced else 0.5)
            self.link.send(self.link.conn.mav.timesync_encode(0, self.clock_ns()))
        self._run_transactions(now)
        self._finish_refusal(now)
        self._update_link(now)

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
            if msg.tc1 == 0:  # PX4 syncing to us: answer with our time
                self.link.send(self.link.conn.mav.timesync_encode(self.clock_ns(), msg.ts1))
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

    # --- arming and mode ----------------------------------------------------------------------
    def request_arm(self, arm: bool, now: float) -> CommandRequest:
        """MAV_CMD_COMPONENT_ARM_DISARM with ACK check and bounded retries."""
        name = "arm" if arm else "disarm"
        req = CommandRequest(
            name,
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0 if arm else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        )
        # Disarming is always attempted; arming needs an autopilot that is there.
        if arm and self._link_state == LINK_LOST:
            req.finish(False, f"arm refused: {self._no_link_reason(now)}")
            self._record(req)
            return req
        return self._start(req, now)

    @staticmethod
    def _set_mode_request(name: str, main_mode: int, sub_mode: int = 0) -> CommandRequest:
        """MAV_CMD_DO_SET_MODE to a PX4 custom main / sub mode (px4_custom_mode.h)."""
        params = (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main_mode))
        return CommandRequest(
            name, mavlink.MAV_CMD_DO_SET_MODE, (*params, float(sub_mode), 0.0, 0.0, 0.0, 0.0)
        )

    def request_offboard(self, now: float) -> CommandRequest:
        """MAV_CMD_DO_SET_MODE to PX4 OFFBOARD (main mode 6), once set-points are streaming."""
        req = self._set_mode_request("offboard", px4.MAIN_MODE_OFFBOARD)
        self._landing_commanded = False  # a new flight phase: a stream lost now is an error
        self._update_streaming(now)
        streamed_s = now - self._stream_started_s if self._streaming else 0.0
        if self._link_state == LINK_LOST:
            req.finish(False, f"offboard refused: {self._no_link_reason(now)}")
        elif not self._streaming:
            req.finish(
                False,
                "offboard refused: no fresh command, so no set-point stream (PX4 rejects "
                "OFFBOARD without one); publish commands first",
            )
        elif streamed_s < self.cfg.offboard_min_stream_s:
            req.finish(
                False,
                f"offboard refused: set-points streamed for {streamed_s:.2f} s only, PX4 "
                f"needs > {self.cfg.offboard_min_stream_s} s (offboard_min_stream_s)",
            )
            # only early: the caller retries (the flight director does every 0.5 s), nothing
            # went wrong; as a WARN it stood in every flight's relay log
            self._record(req, level="info")
            return req
        if req.done:
            self._record(req)
            return req
        return self._start(req, now)

    def request_land(self, now: float) -> CommandRequest:
        """MAV_CMD_DO_SET_MODE to PX4 AUTO.LAND (main mode 4, sub mode 6): the autopilot lands
        on its own from now, instead of holding the last set-point until its offboard-loss
        failsafe (COM_OF_LOSS_T) when the set-points stop. Needs the link, as arming does."""
        req = self._set_mode_request("land", px4.MAIN_MODE_AUTO, px4.AUTO_SUB_MODE_LAND)
        if self._link_state == LINK_LOST:
            req.finish(False, f"land refused: {self._no_link_reason(now)}")
            self._record(req)
            return req
        req.add_done_callback(self._on_land_done)
        return self._start(req, now)

    def _on_land_done(self, req: CommandRequest) -> None:
        if req.success:
            self._landing_commanded = True

    def _no_link_reason(self, now: float) -> str:
        if self._hb_received_s == -math.inf:
            return "no HEARTBEAT ever received from the autopilot"
        return f"no autopilot HEARTBEAT for {self.heartbeat_age_s(now):.1f} s (link lost)"

    def _start(self, req: CommandRequest, now: float) -> CommandRequest:
        old = self._pending.pop(req.command, None)
        if old is not None:
            old.finish(False, f"{old.name}: superseded by a new {req.name} request")
            self._record(old)
        self._pending[req.command] = req
        self._send_command(req, now)
        return req

    def _send_command(self, req: CommandRequest, now: float) -> None:
        msg = self.link.conn.mav.command_long_encode(
            self.cfg.target_system,
            self.cfg.target_component,
            req.command,
            min(req.attempts, 255),  # confirmation: 0 first, +1 per retransmission
            *req.params,
        )
        req.attempts += 1
        req.last_sent_s = now
        self.link.send(msg)

    def _run_transactions(self, now: float) -> None:
        for command, req in list(self._pending.items()):
            if now - req.last_sent_s < self.cfg.ack_timeout_s:
                continue
            if req.attempts <= self.cfg.max_retries:
                self._event(
                    "warn",
                    f"{req.name}: no COMMAND_ACK after {self.cfg.ack_timeout_s} s, retry "
                    f"{req.attempts}/{self.cfg.max_retries}",
                )
                self._send_command(req, now)
            else:
                del self._pending[command]
                req.finish(
                    False,
                    f"{req.name}: autopilot never answered ({req.attempts} attempts, "
                    f"ack_timeout_s = {self.cfg.ack_timeout_s} s)",
                )
                self._record(req)

    def _handle_ack(self, msg, now: float) -> None:
        req = self._pending.get(int(msg.command))
        if req is None:
            return
        result = int(msg.result)
        name = _RESULT_NAMES.get(result, str(result))
        if result == mavlink.MAV_RESULT_ACCEPTED:
            del self._pending[req.command]
            req.finish(True, f"{req.name}: accepted by PX4", result)
        elif result == mavlink.MAV_RESULT_IN_PROGRESS:
            req.last_sent_s = now  # PX4 is working on it: wait another ack_timeout_s
            return
        elif result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
            # PX4 refuses with TEMPORARILY_REJECTED (an arming check failed) and says why in
            # EVENTs: re-sending cannot help. For an arm, ask PX4 to report its arming checks
            # (MAV_CMD_RUN_PREARM_CHECKS) and answer with the reasons that come.
            del self._pending[req.command]
            self._reasons = []
            if req.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.link.send(
                    self.link.conn.mav.command_long_encode(
                        self.cfg.target_system,
                        self.cfg.target_component,
                        mavlink.MAV_CMD_RUN_PREARM_CHECKS,
                        0,
                        *(0.0,) * 7,
                    )
                )
            self._awaiting_reason = (req, name, now + REASON_WAIT_S)
            return
        else:
            del self._pending[req.command]
            req.finish(False, f"{req.name}: PX4 answered {name}", result)
        self._record(req)

    def _finish_refusal(self, now: float) -> None:
        """End a refused request with PX4's reasons once they had REASON_WAIT_S to come."""
        if self._awaiting_reason is None or now < self._awaiting_reason[2]:
            return
        req, result_name, _ = self._awaiting_reason
        self._awaiting_reason = None
        why = "; ".join(dict.fromkeys(self._reasons)) or "PX4 gave no reason"
        self.autopilot_message = f"{req.name} refused: {why}"  # the reasons, not just the last
        req.finish(False, f"{req.name}: PX4 answered {result_name}: {why}")
        self._record(req)

    def _record(self, req: CommandRequest, level: str | None = None) -> None:
        """Keep the request's result; logged as info, or error when refused (unless `level`)."""
        self.last_command_result = req.message
        self._event(level or ("info" if req.success else "error"), req.message)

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
