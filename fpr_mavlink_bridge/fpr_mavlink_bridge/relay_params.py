"""The relay node's ROS parameters (name: default, type, description, range) and the
installed thrust curve's default path and read; no rclpy."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from rcl_interfaces.msg import ParameterType

if TYPE_CHECKING:
    from fpr_mavlink_bridge.thrust_curve import ThrustCurve

_F = ParameterType.PARAMETER_DOUBLE
_I = ParameterType.PARAMETER_INTEGER
_S = ParameterType.PARAMETER_STRING
_B = ParameterType.PARAMETER_BOOL

# name: (default, type, description, (min, max) or None)
PARAMETERS: dict[str, tuple[Any, int, str, tuple[float, float] | None]] = {
    "drone_index": (
        0,
        _I,
        "0-based drone index in the robot description; topics use k = +1",
        (0, 254),
    ),
    "drone_name": ("", _S, "drone name in the robot description; empty = drone<k>", None),
    "connection": (
        "udpin:0.0.0.0:14540",
        _S,
        "MAVLink link: '/dev/ttyAMA0:921600' (serial:baud), 'udpin:<host>:<port>' "
        "(listen; PX4 SITL sends to 14540), 'udpout:<host>:<port>' (send first)",
        None,
    ),
    "source_system": (1, _I, "our MAVLink system id (same vehicle as the autopilot)", (1, 255)),
    "source_component": (
        191,
        _I,
        "our MAVLink component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER)",
        (1, 255),
    ),
    "target_system": (1, _I, "the autopilot's MAVLink system id (PX4 MAV_SYS_ID)", (1, 255)),
    "target_component": (1, _I, "the autopilot's MAVLink component id", (0, 255)),
    "command_timeout_s": (
        0.1,
        _F,
        "watchdog: stop streaming when the newest command is older than this [s]",
        (0.01, 1.0),
    ),
    "setpoint_rate_hz": (
        50.0,
        _F,
        "re-send rate of the fresh set-point, and tick rate [Hz]",
        (5.0, 500.0),
    ),
    "heartbeat_rate_hz": (2.0, _F, "companion HEARTBEAT rate [Hz] (PX4 wants >= 2)", (2.0, 50.0)),
    "status_rate_hz": (10.0, _F, "DroneStatus publication rate [Hz]", (0.5, 100.0)),
    "ack_timeout_s": (0.5, _F, "wait this long for COMMAND_ACK before a retry [s]", (0.05, 5.0)),
    "max_retries": (3, _I, "COMMAND_LONG retransmissions after the first attempt", (0, 20)),
    "link_degraded_after_s": (
        1.5,
        _F,
        "link DEGRADED when no autopilot HEARTBEAT for this [s]",
        (0.2, 30.0),
    ),
    "link_lost_after_s": (
        3.0,
        _F,
        "link LOST when no autopilot HEARTBEAT for this [s]",
        (0.5, 60.0),
    ),
    "offboard_min_stream_s": (
        1.0,
        _F,
        "set-points must have streamed this long before "
        "~/set_offboard asks PX4 (a steady stream, not a first packet) [s]",
        (0.0, 10.0),
    ),
    "max_command_thrust_n": (
        40.0,
        _F,
        "commands above this thrust are rejected as out of range "
        "(below it, thrust beyond the curve's maximum is clamped) [N]",
        (1.0, 1000.0),
    ),
    "quaternion_norm_tolerance": (
        0.01,
        _F,
        "reject attitudes with | |q| - 1 | above this",
        (1e-6, 0.49),
    ),
    "setpoint_time_source": (
        "relay",
        _S,
        'SET_ATTITUDE_TARGET.time_boot_ms: "relay" (ms since relay start) or "command_stamp" '
        "(the command's stamp, for a lockstep simulation)",
        None,
    ),
    "signing_key_file": (
        "",
        _S,
        "file with the 32-byte MAVLink 2 signing key (raw or 64 hex digits; {k} in the path: "
        "the drone's number); empty = signing off",
        None,
    ),
    "thrust_curve_file": (
        "",
        _S,
        "thrust curve YAML; empty = fpr_config's params/thrust_curve.yaml",
        None,
    ),
    "px4_events_file": (
        "",
        _S,
        "PX4's event metadata (etc/extras/all_events.json.xz of the PX4 build) to name PX4's "
        "EVENT reasons; empty = events logged by id",
        None,
    ),
    "px4_params": (
        "check",
        _S,
        "PX4 parameters the flight depends on (px4_params.PX4_REQUIREMENTS, with vision_body "
        "VISION_REQUIREMENTS too), read at configure: "
        '"check" refuses to activate naming each wrong one, "set" sets them, "skip" skips (an '
        "autopilot without the parameter protocol)",
        None,
    ),
    "vision_body": (
        "",
        _S,
        "forward this MOCAP body's pose (from vision_topic) to PX4 as external vision (ODOMETRY, "
        "each frame, stamped at exposure in PX4's time via TIMESYNC); empty = off",
        None,
    ),
    "timesync_clock": (
        "system",
        _S,
        "the clock TIMESYNC runs on, that of the vision stamps: "
        '"system" (the relay\'s system clock; a lab\'s MOCAP computer synced to it) | "sim" '
        "(/clock: simulated MOCAP frames carry simulated time, and PX4 SITL in lockstep runs "
        "on it)",
        None,
    ),
    "px4_setpoint_barrier": (
        False,
        _B,
        "after each set-point forwarded, a TIMESYNC marker; on PX4's echo (PX4 holds the "
        "set-point, px4_barrier) publish its command stamp on /fpr/drone<k>/px4_holds, which "
        "fpr_sim's px4_sitl lockstep waits for; false = off (the real robot, the emulated PX4)",
        None,
    ),
    "vision_topic": (
        "/mocap/frame",
        _S,
        "vision_body's source: a fpr_msgs/MocapFrame topic (vision_topic_type MocapFrame), or "
        "that body's own geometry_msgs/PoseStamped topic from a lab's driver (PoseStamped)",
        None,
    ),
    "vision_topic_type": ("MocapFrame", _S, "MocapFrame | PoseStamped", None),
    "autostart": (False, _B, "configure and activate on start (no lifecycle manager)", None),
    "max_clock_offset_s": (
        0.0,
        _F,
        "refuse to arm when the clock offset to the commands' stamps (DroneStatus."
        "clock_offset_s) is unknown or beyond this [s]; 0 = no check (simulated-time stamps)",
        (0.0, 60.0),
    ),
    "trace_file": (
        "",
        _S,
        "write a wall-clock trace of the set-points sent (stamp, CLOCK_MONOTONIC; the layout "
        "of fpr_model.stamp_trace) to this JSON file at exit; empty = off",
        None,
    ),
}


def default_thrust_curve_file() -> Path | None:
    """share/fpr_config/params/thrust_curve.yaml if fpr_config is installed."""
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("fpr_config")) / "params" / "thrust_curve.yaml"
    except Exception:
        return None
    return p if p.is_file() else None


def load_relay_thrust_curve(path: str, parameter: str = "thrust_curve_file") -> ThrustCurve:
    """The thrust curve of the YAML at `path`, or fpr_config's installed one when `path` is
    empty (the relay's thrust_curve_file, fpr_calibrate_thrust's --curve). ConfigError naming
    `parameter`."""
    from fpr_mavlink_bridge.relay_config import ConfigError  # pymavlink: only when reading
    from fpr_mavlink_bridge.thrust_curve import load_thrust_curve

    if path:
        try:
            return load_thrust_curve(path)
        except ValueError as exc:
            raise ConfigError(f"{parameter} = {path!r}: {exc}") from None
    found = default_thrust_curve_file()
    if found is None:
        raise ConfigError(
            f"{parameter} = '': fpr_config's params/thrust_curve.yaml is not installed; "
            "give the path of a thrust curve YAML"
        )
    return load_thrust_curve(found)
