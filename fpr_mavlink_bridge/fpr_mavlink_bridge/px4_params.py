"""The PX4 parameters a flying FPR depends on, and the check of values read from PX4."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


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
