"""The relay's status snapshot and its /diagnostics verdict (no ROS)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

LINK_OK = 0
LINK_DEGRADED = 1
LINK_LOST = 2
LINK_NAMES = {LINK_OK: "OK", LINK_DEGRADED: "DEGRADED", LINK_LOST: "LOST"}


# --- status -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RelayStatus:
    """Snapshot for DroneStatus. Attitude ENU/FLU (x, y, z, w), zeros when not yet received."""

    armed: bool
    flight_mode: str
    px4_custom_mode: int
    offboard_active: bool
    #: PX4 would arm now: its pre-arm checks pass (SYS_STATUS), False before the first one
    ready_to_arm: bool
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
