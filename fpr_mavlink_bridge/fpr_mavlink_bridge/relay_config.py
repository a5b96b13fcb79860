"""The relay's settings, its connection and signing key, and command validation (no ROS)."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

# pymavlink picks MAVLink 1 or 2 when first imported; this relay speaks MAVLink 2 only.
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from fpr_mavlink_bridge import frames  # noqa: E402
from fpr_mavlink_bridge.thrust_curve import ThrustCurve  # noqa: E402

mavlink = mavutil.mavlink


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


def read_signing_key(path: str | Path, parameter: str = "signing_key_file") -> bytes:
    """32-byte MAVLink 2 signing key from a file: 32 raw bytes, or 64 hex digits (text); the
    relay's and the emulated PX4's (fpr_sim). ConfigError naming `parameter` and the file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{parameter} = {str(p)!r}: cannot read: {exc}") from None
    if len(raw) == 32:
        return raw
    text = raw.decode("ascii", errors="replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise ConfigError(
        f"{parameter} = {str(p)!r}: expected 32 raw bytes or 64 hex digits, got {len(raw)} bytes"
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
