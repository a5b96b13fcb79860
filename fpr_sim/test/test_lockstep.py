"""The lockstep rules of fpr_sim, without ROS: the gate on command stamps, the pipelined hold
(a stepped period goes out only once the frame published last is answered) and which drones
the gate stops waiting for."""

from __future__ import annotations

import math

from fpr_sim.lockstep import (
    LockstepAction,
    LockstepGate,
    drones_not_waited_for,
    lockstep_action,
    lockstep_pacing,
    lockstep_waits,
    pacing_message,
)

DT = 0.005


def gate_at(*stamps: float) -> LockstepGate:
    g = LockstepGate(len(stamps))
    for k, s in enumerate(stamps):
        if math.isfinite(s):
            g.on_command(k, s)
    return g


def test_gate_engages_with_every_drones_first_command_and_keeps_the_newest_stamp():
    g = LockstepGate(2)
    assert not g.engaged and not g.ready(0.0) and g.missing(0.0) == [0, 1]
    g.on_command(0, 0.010)
    assert not g.engaged and g.missing(0.010) == [1]
    g.on_command(1, 0.010)
    assert g.engaged and g.ready(0.010) and not g.ready(0.015)
    g.on_command(0, 0.005)  # a late, older answer does not move the drone back
    assert g.stamps[0] == 0.010 and g.ready(0.010)
    # stamps are whole milliseconds of simulated time in floats: a micro-second of slack
    assert g.ready(0.0100005)


def test_plain_lockstep_steps_once_the_frame_is_answered():
    assert lockstep_action(gate_at(0.010, 0.005), False, None, 0.010) == LockstepAction(
        waiting_for_s=0.010
    )
    assert lockstep_action(gate_at(0.010, 0.010), False, None, 0.010) == LockstepAction(step=True)
    # no frame delivered yet: nothing to wait for
    assert lockstep_action(gate_at(-math.inf, -math.inf), False, None, None).step


def test_pipelined_holds_a_period_until_the_last_published_frame_is_answered():
    # period t_k = 0.020 was stepped and held; frame 0.015 went out last; the next period's
    # commands answer frame 0.010 (one period of command delay)
    g = gate_at(0.010, 0.010)
    a = lockstep_action(g, True, 0.015, 0.010)
    assert a == LockstepAction(waiting_for_s=0.015)  # neither published nor stepped
    # both answered 0.015: publish the held period, and the next one can step at once
    a = lockstep_action(gate_at(0.015, 0.015), True, 0.015, 0.010)
    assert a == LockstepAction(publish_held=True, step=True)
    # published, but the next period's own frame is not answered yet: publish, then wait
    a = lockstep_action(gate_at(0.015, 0.015), True, 0.015, 0.020)
    assert a == LockstepAction(publish_held=True, waiting_for_s=0.020)
    # nothing held: the held frame's stamp does not matter
    assert lockstep_action(gate_at(0.010, 0.010), False, 0.015, 0.010).step


def test_drones_not_waited_for():
    # lost link; flew and left OFFBOARD (failsafe or landed); given up on; flying normally
    assert drones_not_waited_for(
        blacked_out=[True, False, False, False],
        flown=[True, True, False, True],
        flying=[True, False, False, True],
        silent=[False, False, True, False],
    ) == [True, True, True, False]
    # before the first arming nobody has flown: every drone is waited for (lockstep bring-up)
    assert drones_not_waited_for([False] * 3, [False] * 3, [False] * 3, [False] * 3) == [False] * 3


def test_a_command_stamped_in_the_future_never_satisfies_a_wait():
    """Issue 26, finding 1: one command stamped 1014 s satisfied every later wait (the gate kept
    the maximum). Beyond the simulated time + future_window_s it is not taken, and counted."""
    g = LockstepGate(2, future_window_s=0.05)
    assert g.on_command(0, 1.0, now_s=1.0) and g.on_command(1, 1.0, now_s=1.0)
    assert not g.on_command(0, 1014.0, now_s=1.005)
    assert not g.on_command(1, math.nan, now_s=1.005)
    assert g.future_rejected == 2 and g.stamps == [1.0, 1.0]
    assert not g.ready(1.005) and g.missing(1.005) == [0, 1]
    assert g.on_command(0, 1.005, now_s=1.005) and g.on_command(1, 1.005, now_s=1.005)
    assert g.ready(1.005)


def test_pacing_follows_the_wall_clock_with_no_drone_to_wait_for_or_a_silent_one():
    # commands on topics: no autopilot takes set-points, every drone is waited for, not paced
    p = lockstep_pacing([], [False] * 3, [], [False] * 3)
    assert p.released == [] and not p.none_left and not p.paced
    # two emulated endpoints, both flown and out of OFFBOARD: none left, paced
    p = lockstep_pacing([False, False], [True, True], [False, False], [False, False])
    assert p.released == [True, True] and p.none_left and p.paced
    assert "no autopilot takes set-points" in pacing_message(1.0, p, [False, False])
    # one flying, the other given up on (silent): it is released, and time is paced
    p = lockstep_pacing([False, False], [True, True], [True, True], [False, True])
    assert p.released == [False, True] and not p.none_left and p.paced
    assert "drone(s) [2] stopped sending" in pacing_message(2.5, p, [False, True])
    # every drone streaming again
    p = lockstep_pacing([False, False], [True, True], [True, True], [False, False])
    assert not p.paced
    assert pacing_message(3.0, p, [False, False]).endswith("every drone sends set-points again")


def test_lockstep_waits_for_the_frame_its_commands_answer():
    # clock gate: the period start, minus the command delay
    assert lockstep_waits(False, [None], 0.100, 0.0) == (0.100, 0.100)
    assert lockstep_waits(False, [None, None], 0.100, DT) == (0.100 - DT, 0.100 - DT)
    # MOCAP gate: the held period answers the newest delivery, the next the oldest kept
    assert lockstep_waits(True, [0.090, 0.095], 0.100, DT) == (0.095, 0.090)
    assert lockstep_waits(True, [None], 0.100, 0.0) == (None, None)  # nothing delivered
