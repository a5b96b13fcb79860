"""The flight director's phases and rules, pure (no rclpy): its errors, the phase and go-gate
enums, and the small decisions the sequence (flight_sequence) takes from observations: which
lifecycle transitions a node needs, whether a part of the graph is lost, which drones to land,
the go service's answer and the progress line."""

from __future__ import annotations

import math
from enum import Enum, IntEnum, StrEnum

#: ControllerDiagnostics.STATE_* the flight watches (kept numeric: no msgs here)
CONTROLLER_TRACKING, CONTROLLER_HOLD, CONTROLLER_DESCEND, CONTROLLER_FINISHED = 1, 2, 3, 4

#: the state a lifecycle transition ends in, by the director's label for it
GOAL_STATE = {"configure": "inactive", "activate": "active", "deactivate": "inactive"}


class FlightError(RuntimeError):
    """The flight cannot go on: the director lands, then exits 1."""


class ProcessLost(FlightError):
    """fpr_fly said (SIGUSR1) that a process of the graph died: an abort that no retry of a
    service call may swallow (a retry loop takes a FlightError for a lost answer)."""


class Phase(IntEnum):
    """Where the director is, in order; from LANDING on it is landing (or done)."""

    BRING_UP = 0  # configure and activate the managed nodes in startup order
    HEALTH = 1  # a fresh state estimate, every relay linked
    ARMING = 2  # feasibility, OFFBOARD, arm
    GO_GATE = 3  # settle, then (wait_for_go) hover on the first sample until ~/go
    FLIGHT = 4  # the trajectory runs
    LANDING = 5  # the controller's descent, or AUTO.LAND through the relays
    TOUCHDOWN = 6  # waiting for the platform (or the drones) at rest
    SHUTDOWN = 7  # disarm, deactivate in reverse order
    DONE = 8

    @property
    def landing(self) -> bool:
        """True from LANDING on: a lost process is then no new abort."""
        return self >= Phase.LANDING


class GoPhase(StrEnum):
    """The go gate (wait_for_go): before the hover on the first sample, waiting in it, go given,
    trajectory started. Equal to its value as a string."""

    BEFORE = "before"
    WAITING = "waiting"
    GIVEN = "given"
    STARTED = "started"

    def advanced(self, to: GoPhase | None) -> GoPhase:
        """The gate only moves forward: `to` if it comes later than this phase, else this one
        (a go given before the hover began stays given)."""
        order = list(GoPhase)
        return to if to is not None and order.index(to) > order.index(self) else self


class FlightEvent(Enum):
    """What one controller diagnostic means for the flight (`flight_event`)."""

    NONE = "none"
    FINISHED = "finished"  # land, then shut down
    DESCEND = "descend"  # the controller's controlled descent: abort
    HOLD_ENTERED = "hold entered"  # tolerated, logged
    HOLD_LEFT = "hold left"  # back to tracking, logged


def positive_seconds(name: str, value: object) -> float:
    """A duration parameter [s] given as int or float, > 0; ValueError naming it otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} = {value!r}: must be a number of seconds")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} = {value!r}: must be finite and > 0 [s]")
    return float(value)


def go_answer(wait_for_go: bool, phase: str) -> tuple[bool, str]:
    """The answer to ~/go (success, message) in a go-gate phase (GoPhase or its value)."""
    if not wait_for_go:
        return False, "not waiting for go: wait_for_go is false (the trajectory starts by itself)"
    if phase == GoPhase.BEFORE:
        return True, "go noted: the trajectory starts once the drones are armed and settled"
    if phase == GoPhase.WAITING:
        return True, "go: the trajectory starts now"
    if phase == GoPhase.GIVEN:
        return False, "go was already given"
    return False, "the trajectory has already started"


def bring_up_transitions(label: str) -> list[str]:
    """The transitions that make a lifecycle node in state `label` active, in order;
    ValueError for a state it cannot be brought up from (finalized, or a transition state)."""
    if label == "unconfigured":
        return ["configure", "activate"]
    if label == "inactive":
        return ["activate"]
    if label == "active":
        return []
    raise ValueError(f"is {label!r}, cannot bring it up")


def flight_event(state: int | None, holding: bool) -> FlightEvent:
    """The controller's diagnostic state (None: none yet) in flight, given whether the last one
    was HOLD."""
    if state is None:
        return FlightEvent.NONE
    if state == CONTROLLER_FINISHED:
        return FlightEvent.FINISHED
    if state == CONTROLLER_HOLD and not holding:
        return FlightEvent.HOLD_ENTERED
    if holding and state == CONTROLLER_TRACKING:
        return FlightEvent.HOLD_LEFT
    if state == CONTROLLER_DESCEND:
        return FlightEvent.DESCEND
    return FlightEvent.NONE


def part_lost(
    diag_age_s: float,
    statuses: dict,
    status_ages_s: dict,
    drones: list[tuple[int, str]],
    t_out_s: float,
) -> str | None:
    """Why the flight must abort, or None: no controller diagnostics for t_out_s [s wall], or a
    drone (index, relay name) whose status (a DroneStatus-like object: armed,
    offboard_active, flight_mode) is missing or older than t_out_s, or that left OFFBOARD or
    disarmed (its failsafe fired)."""
    if diag_age_s > t_out_s:
        return f"no controller output for {diag_age_s:.1f} s (controller lost)"
    for i, name in drones:
        s = statuses.get(i)
        if s is None or status_ages_s[i] > t_out_s:
            every = ", ".join(f"{k + 1}: {a:.2f}" for k, a in sorted(status_ages_s.items()))
            return (
                f"drone {i + 1}: no status for {status_ages_s.get(i, math.inf):.1f} s "
                f"({name} or its link lost; status ages [s] {every})"
            )
        if not s.armed or not s.offboard_active:
            return (
                f"drone {i + 1}: autopilot left OFFBOARD (mode {s.flight_mode}, "
                f"armed {s.armed}): its failsafe fired"
            )
    return None


def drones_to_land(
    drones: list[tuple[int, str]],
    statuses: dict,
    status_ages_s: dict,
    fresh_s: float,
    arming_began: bool,
) -> list[str]:
    """The relays (names) of `drones` (index, relay name) that the landing and the disarm
    address: a drone whose last status (DroneStatus-like: armed) said armed, and once the
    director began arming, one whose state it does not know (no status, or none in fresh_s
    [s]). A drone known disarmed, or never armed before an abort in the bring-up, is on the
    ground: its relay is not asked (an unreachable relay cost each of its calls' timeouts)."""
    out = []
    for i, name in drones:
        s = statuses.get(i)
        unknown = s is None or status_ages_s.get(i, math.inf) > fresh_s
        if (s is not None and s.armed) or (arming_began and unknown):
            out.append(name)
    return out


def progress_line(trajectory_time_s: float, wall_s: float, error: list, thrust_n: list) -> str:
    """The flight's progress print: trajectory time, wall time, position error [mm], thrusts."""
    pos_mm = [1000 * x for x in error[:3]] if len(error) >= 3 else []
    thr = ", ".join(f"{t:.1f}" for t in thrust_n)
    return (
        f"t = {trajectory_time_s:6.2f} s (wall {wall_s:5.1f} s)"
        f" | e_xyz = {', '.join(f'{x:+.1f}' for x in pos_mm)} mm | thrust = {thr} N"
    )
