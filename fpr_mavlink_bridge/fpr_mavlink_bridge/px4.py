"""PX4 facts the relay relies on (no pymavlink needed, so the emulated autopilot can share them).

PX4 packs its mode into HEARTBEAT.custom_mode as union px4_custom_mode: bits 16-23 main mode,
bits 24-31 sub mode (src/modules/commander/px4_custom_mode.h). MAV_CMD_DO_SET_MODE takes
param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main mode, param3 = sub mode.
"""

from __future__ import annotations

MAIN_MODE_MANUAL = 1
MAIN_MODE_ALTCTL = 2
MAIN_MODE_POSCTL = 3
MAIN_MODE_AUTO = 4
MAIN_MODE_ACRO = 5
MAIN_MODE_OFFBOARD = 6
MAIN_MODE_STABILIZED = 7
MAIN_MODE_RATTITUDE = 8
# AUTO sub modes used here (px4_custom_mode.h)
AUTO_SUB_MODE_LOITER = 3
AUTO_SUB_MODE_LAND = 6

_MAIN_NAMES = {
    MAIN_MODE_MANUAL: "MANUAL",
    MAIN_MODE_ALTCTL: "ALTCTL",
    MAIN_MODE_POSCTL: "POSCTL",
    MAIN_MODE_AUTO: "AUTO",
    MAIN_MODE_ACRO: "ACRO",
    MAIN_MODE_OFFBOARD: "OFFBOARD",
    MAIN_MODE_STABILIZED: "STABILIZED",
    MAIN_MODE_RATTITUDE: "RATTITUDE",
}
_AUTO_SUB_NAMES = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
    10: "VTOL_TAKEOFF",
}

# MAVLink base_mode flags (MAV_MODE_FLAG), restated so this module needs no pymavlink.
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


def custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """HEARTBEAT.custom_mode value for a PX4 main/sub mode."""
    return ((main_mode & 0xFF) << 16) | ((sub_mode & 0xFF) << 24)


def main_mode(custom: int) -> int:
    """PX4 main mode from HEARTBEAT.custom_mode."""
    return (int(custom) >> 16) & 0xFF


def sub_mode(custom: int) -> int:
    """PX4 sub mode from HEARTBEAT.custom_mode."""
    return (int(custom) >> 24) & 0xFF


def mode_name(base_mode: int, custom: int) -> str:
    """Human-readable PX4 mode, e.g. "OFFBOARD", "POSCTL", "AUTO.LAND"; "UNKNOWN(...)" otherwise."""
    if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"UNKNOWN(base_mode={base_mode})"
    main = main_mode(custom)
    name = _MAIN_NAMES.get(main)
    if name is None:
        return f"UNKNOWN(main={main})"
    if main == MAIN_MODE_AUTO:
        sub = sub_mode(custom)
        return f"AUTO.{_AUTO_SUB_NAMES.get(sub, str(sub))}"
    return name


def is_offboard(base_mode: int, custom: int) -> bool:
    """True when the HEARTBEAT says PX4 is in OFFBOARD (main mode 6)."""
    return bool(base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and (
        main_mode(custom) == MAIN_MODE_OFFBOARD
    )


def is_armed(base_mode: int) -> bool:
    """True when HEARTBEAT.base_mode has MAV_MODE_FLAG_SAFETY_ARMED."""
    return bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
