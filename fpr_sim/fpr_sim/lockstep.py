"""The simulator's lockstep pacing (no ROS): the gate on command stamps, the pipelined hold (a
stepped period goes out only once the frame published last is answered), which drones the gate
stops waiting for, and when simulated time is paced by the wall clock instead (docs/sim.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass


class LockstepGate:
    """Lockstep rule: the period starting at t_k runs only when every drone's latest command is
    stamped >= t_k (stamps in seconds of simulated time). Engaged once every drone has sent one.
    A stamp more than future_window_s ahead of the simulated time now_s is not taken (counted in
    future_rejected): it would satisfy every later wait and end the lockstep."""

    def __init__(self, n: int, future_window_s: float = math.inf) -> None:
        self.stamps = [-math.inf] * n
        self.future_window_s = float(future_window_s)
        self.future_rejected = 0

    def on_command(self, index: int, stamp_s: float, now_s: float = -math.inf) -> bool:
        """Take drone index's command stamp [s]; False (ignored) when from the future or NaN."""
        stamp_s = float(stamp_s)
        if not math.isfinite(stamp_s) or (
            math.isfinite(now_s) and stamp_s > now_s + self.future_window_s
        ):
            self.future_rejected += 1
            return False
        self.stamps[index] = max(self.stamps[index], stamp_s)
        return True

    @property
    def engaged(self) -> bool:
        return all(math.isfinite(s) for s in self.stamps)

    def ready(self, t_k: float, tolerance_s: float = 1e-6) -> bool:
        return all(s >= t_k - tolerance_s for s in self.stamps)

    def missing(self, t_k: float, tolerance_s: float = 1e-6) -> list[int]:
        return [i for i, s in enumerate(self.stamps) if s < t_k - tolerance_s]


@dataclass(frozen=True)
class LockstepAction:
    """What an engaged lockstep loop does now (lockstep_action)."""

    #: publish the period stepped last and held back (its /clock, MOCAP frame, telemetry)
    publish_held: bool = False
    #: step one control period
    step: bool = False
    #: when not stepping: the command stamp every drone still has to reach [s of sim time]
    waiting_for_s: float | None = None


def lockstep_action(
    gate: LockstepGate, held: bool, held_wait_s: float | None, next_wait_s: float | None
) -> LockstepAction:
    """The lockstep rule, pipelined or not (docs/sim.md, "Pipelined lockstep").

    held: a period was stepped and its outputs are held back (pipelined lockstep); it goes out
    once every drone has answered held_wait_s, the frame published last, so that an answer is
    stamped with its own frame's period and counts for that frame alone. Then the next period
    steps once every drone has answered next_wait_s (the frame its commands answer). None: no
    frame to wait for (nothing delivered yet)."""
    publish = False
    if held:
        if held_wait_s is not None and not gate.ready(held_wait_s):
            return LockstepAction(waiting_for_s=held_wait_s)
        publish = True
    if next_wait_s is None or gate.ready(next_wait_s):
        return LockstepAction(publish_held=publish, step=True)
    return LockstepAction(publish_held=publish, waiting_for_s=next_wait_s)


def drones_not_waited_for(
    blacked_out: list[bool], flown: list[bool], flying: list[bool], silent: list[bool]
) -> list[bool]:
    """Per drone, whether lockstep stops waiting for its commands: nothing can arrive over a
    lost link (blacked_out); an autopilot that has left OFFBOARD or disarmed after flying takes
    no set-points (flown and not flying); a drone given up on once (silent) sends none. Before
    the first arming every streaming drone is waited for, so the bring-up is lockstep too."""
    return [
        b or (f and not fl) or s
        for b, f, fl, s in zip(blacked_out, flown, flying, silent, strict=True)
    ]


@dataclass(frozen=True)
class Pacing:
    """Who the engaged lockstep waits for, and whether the wall clock paces simulated time."""

    #: per autopilot that takes set-points: the gate does not wait for it (drones_not_waited_for)
    released: list[bool]
    #: no autopilot takes set-points (every one released): time follows the wall clock
    none_left: bool
    #: simulated time runs no faster than the wall clock: no drone to wait for, or a silent one
    paced: bool


def lockstep_pacing(
    blacked_out: list[bool], flown: list[bool], flying: list[bool], silent: list[bool]
) -> Pacing:
    """Pacing of the engaged lockstep for the len(flying) autopilots that take set-points (0 with
    commands on topics: every drone is waited for). `blacked_out` may be empty (no MAVLink
    endpoints); `silent` covers every drone. With no drone to wait for, or one that stopped
    sending, simulated time runs no faster than the wall clock: waiting would stall the world,
    racing would run it ahead of what the silent drone's autopilot would live through."""
    m = len(flying)
    released = drones_not_waited_for(blacked_out or [False] * m, flown[:m], flying, silent[:m])
    none_left = m > 0 and all(released)
    return Pacing(released, none_left, none_left or any(silent))


def pacing_message(t_k: float, pacing: Pacing, silent: list[bool]) -> str:
    """The log line when the lockstep's pacing changes at simulated time t_k [s]."""
    if not pacing.paced:
        return f"lockstep: at t = {t_k:.3f} s every drone sends set-points again"
    why = (
        "no autopilot takes set-points (all disarmed or out of OFFBOARD)"
        if pacing.none_left
        else f"drone(s) {[k + 1 for k, x in enumerate(silent) if x]} stopped sending set-points"
    )
    return f"lockstep: at t = {t_k:.3f} s {why}: time runs no faster than the wall clock"


def lockstep_waits(
    gate_on_mocap: bool, await_history: list[float | None], t_k: float, delay_s: float
) -> tuple[float | None, float | None]:
    """(held_wait_s, next_wait_s) for lockstep_action. The commands of a period answer the MOCAP
    sample just delivered (lockstep_gate mocap: its delivery time, the newest of
    `await_history`), or with a command delay the one delivered that many periods ago (the
    oldest); None when none was delivered: nothing to wait for. lockstep_gate clock: the period
    start minus the command delay."""
    if gate_on_mocap:
        return await_history[-1], await_history[0]
    return t_k - delay_s, t_k - delay_s
