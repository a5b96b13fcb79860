"""The director's sequence as a machine (fpr_bringup.flight_sequence.FlightSequence): every phase
transition, every abort reason, and what it asks the node to do, driven by a small world that
answers its requests as a graph would (no rclpy)."""

from __future__ import annotations

import itertools
import math

import pytest

import fpr_bringup.flight_sequence as fs
from fpr_bringup.flight_rules import CONTROLLER_DESCEND, CONTROLLER_HOLD, GoPhase, Phase
from fpr_bringup.flight_sequence import Do, Result
from tests.helpers.director_world import NODES, RELAYS, TICK_S, World, in_phase, when


def assert_ended_as_after_an_abort(w: World) -> None:
    """Exit 1; after the abort: only drones that may be in the air are landed (their relays
    looked at first, drones_to_land), every drone disarmed once arming began and none before,
    the lifecycle nodes deactivated in reverse order; no drone armed after it."""
    assert w.exit_code == 1
    k = next(n for n, a in enumerate(w.actions) if any("FLIGHT ABORTED" in s for s in a.say))
    before = [r for a in w.actions[:k] if (r := a.request) is not None]
    after = [r for a in w.actions[k:] if (r := a.request) is not None]
    assert not any(r.do in (Do.ARM, Do.SET_OFFBOARD, Do.START_TRAJECTORY) for r in after)
    kinds = [(r.do, r.target) for r in after]
    names = [n for _, n in RELAYS]
    if (Do.LAND, "") in kinds:
        land = kinds.index((Do.LAND, ""))
        looked = [t for d, t in kinds[:land] if d is Do.GET_STATE]
        assert looked and looked == [n for n in names if n in looked]
    else:
        assert any(s.startswith("landing: no drone armed") for s in w.said), w.said
    began = any(r.do in (Do.ARM, Do.SET_OFFBOARD) for r in before)
    assert [t for d, t in kinds if d is Do.DISARM] == (names if began else [])
    deactivated = [t for d, t in kinds if d is Do.TRANSITION]
    assert deactivated == [n for n in reversed(NODES) if n in deactivated]
    assert w.phases()[-2:] == [Phase.SHUTDOWN, Phase.DONE]
    assert (Phase.LANDING in w.phases()) == ((Do.LAND, "") in kinds)


# ------------------------------------------------------------------------- the nominal flight
def test_a_nominal_flight_goes_through_every_phase_in_order_and_exits_0():
    w = World().run()
    assert w.exit_code == 0
    assert w.phases() == [
        Phase.BRING_UP,
        Phase.HEALTH,
        Phase.ARMING,
        Phase.GO_GATE,
        Phase.FLIGHT,
        Phase.LANDING,
        Phase.SHUTDOWN,
        Phase.DONE,
    ]
    # bring-up: each lifecycle node's state, then configure and activate, in startup order
    bring_up = [(r.do, r.target, r.transition) for r in w.requests[: 3 * len(NODES)]]
    assert bring_up == [
        x
        for n in NODES
        for x in (
            (Do.GET_STATE, n, None),
            (Do.TRANSITION, n, "configure"),
            (Do.TRANSITION, n, "activate"),
        )
    ]
    assert w.requests[0].retry_s == 60.0  # retried for the step timeout: answers get lost
    order = [r.do for r in w.requests[3 * len(NODES) :]]
    assert order[:3] == [Do.KEEP_PLATFORM, Do.KEEP_DRONES, Do.FEASIBILITY]
    assert w.asked(Do.SET_OFFBOARD) == w.asked(Do.ARM) == ["relay1", "relay2", "relay3"]
    assert order.index(Do.ARM) > max(i for i, d in enumerate(order) if d is Do.SET_OFFBOARD)
    assert w.asked(Do.START_TRAJECTORY) == ["fpr_controller"]
    # the end: land, disarm every drone, deactivate what is active, in reverse order
    assert order.count(Do.LAND) == 1 and order.index(Do.LAND) < order.index(Do.DISARM)
    assert w.asked(Do.DISARM) == ["relay1", "relay2", "relay3"]
    deactivated = [r.target for r in w.requests if r.transition == "deactivate"]
    assert deactivated == list(reversed(NODES))
    assert not any(s.startswith(("FLIGHT ABORTED", "warning")) for s in w.said), w.said
    for line in (
        "all parts healthy",
        "pre-arm feasibility: every thrust within limits, margin 3.1 N",
        "all drones armed in OFFBOARD",
        "trajectory started: trajectory clock starts now",
        "landing: the trajectory's end is not known to be the ground; landing before disarming",
        "flight complete",
        "relay3: disarmed",
    ):
        assert line in w.said, (line, w.said)
    assert any(s.startswith("trajectory finished: 3.0") for s in w.said)
    # the settle: at least settle_s of simulated time between the last arm and the start
    arm_k = max(k for k, a in enumerate(w.actions) if a.request and a.request.do is Do.ARM)
    start_k = next(
        k for k, a in enumerate(w.actions) if a.request and a.request.do is Do.START_TRAJECTORY
    )
    assert w.sims[start_k] - w.sims[arm_k] >= 2.0


def test_nodes_partly_up_get_only_the_missing_transitions():
    w = World()
    w.lifecycle.update(relay1="inactive", relay2="active")
    w.run()
    assert w.exit_code == 0
    ups = [(r.target, r.transition) for r in w.requests if r.do is Do.TRANSITION]
    assert ups[:4] == [
        ("relay1", "activate"),
        ("relay3", "configure"),
        ("relay3", "activate"),
        ("fpr_controller", "configure"),
    ]


def test_arm_false_stops_after_the_health_check_and_arms_nothing():
    w = World(arm=False).run()
    assert w.exit_code == 0 and "flight complete" in w.said
    assert Phase.ARMING not in w.phases()
    assert not w.asked(Do.FEASIBILITY) and not w.asked(Do.ARM) and not w.asked(Do.LAND)
    assert not w.asked(Do.DISARM)  # nothing was armed: nothing to disarm


def test_after_arm_false_a_drone_armed_all_the_same_is_disarmed():
    """Armed by someone else (its status says so) though the director never armed: it is the
    one disarmed."""
    w = World(arm=False)
    w.drone(1, armed=True)
    w.run()
    assert w.asked(Do.DISARM) == ["relay2"]


def test_progress_is_printed_every_period_and_a_hold_is_said_on_entry_and_exit():
    w = World(trajectory_s=12.0, progress_period_s=5.0)

    def hold(on: bool):
        def set_state(w: World) -> None:
            w.controller_state = CONTROLLER_HOLD if on else 0

        return set_state

    w.hooks += [
        when(in_phase(Phase.FLIGHT, 1.0), hold(True)),
        when(in_phase(Phase.FLIGHT, 1.5), hold(False)),
    ]
    w.run()
    assert w.exit_code == 0
    progress = [s for s in w.said if s.startswith("t = ")]
    times = [float(s.split()[2]) for s in progress]  # trajectory time [s]
    assert len(times) == 3 and times[0] <= TICK_S, progress
    step_s = TICK_S + 0.05  # the world's tick and the machine's pause in flight
    assert all(5.0 <= b - a < 5.0 + step_s + 1e-9 for a, b in itertools.pairwise(times)), times
    assert "e_xyz = +1.0, -2.0, +0.5 mm | thrust = 10.0, 10.0, 10.0 N" in progress[0]
    holds = [s for s in w.said if "HOLD" in s or "back to tracking" in s]
    assert len(holds) == 2, holds  # said once on entry, once on exit
    assert holds[0].startswith("controller in HOLD at t = 1.") and holds[0].endswith("message")
    assert holds[1].startswith("controller back to tracking at t = 1.")


# ----------------------------------------------------------------------------- bring-up aborts
def test_a_node_in_an_odd_state_is_named_and_nothing_is_armed():
    w = World()
    w.lifecycle["relay2"] = "finalized"
    w.run()
    assert w.aborted_with() == "relay2 is 'finalized', cannot bring it up"
    assert_ended_as_after_an_abort(w)
    assert Phase.HEALTH not in w.phases()


def test_a_refused_transition_aborts_with_the_nodes_words():
    w = World()
    why = "fpr_controller: transition configure refused (see that node's log)"
    w.answers[(Do.TRANSITION, "fpr_controller")] = lambda r: Result(False, error=why)
    w.run()
    assert w.aborted_with() == why
    assert_ended_as_after_an_abort(w)


def test_no_estimate_times_out_the_health_check_before_any_arming():
    w = World(step_timeout_s=5.0)
    w.estimate_ok = False
    w.run()
    assert (
        w.aborted_with() == "timed out after 5 s waiting for a fresh state estimate on /fpr/state"
    )
    assert not w.asked(Do.FEASIBILITY) and "pre-arm" not in " ".join(w.said)
    assert_ended_as_after_an_abort(w)


def test_a_drone_never_linked_times_out_by_name():
    w = World(step_timeout_s=5.0)
    w.drone(2, link=2)  # LOST
    w.run()
    assert w.aborted_with() == "timed out after 5 s waiting for drone 3 linked to its autopilot"
    assert not w.asked(Do.FEASIBILITY) and Do.KEEP_DRONES not in [r.do for r in w.requests]
    assert_ended_as_after_an_abort(w)


# ------------------------------------------------------------------------------ arming aborts
def test_a_pre_arm_feasibility_refusal_arms_no_drone():
    w = World()
    why = "drone 2 needs 19.2 N at t = 4.10 s, max 18.0 N (margin 0.0 N)"
    w.answers[(Do.FEASIBILITY, "")] = Result(False, why)
    w.run()
    assert w.aborted_with() == f"refusing to arm: {why}"
    assert not w.asked(Do.SET_OFFBOARD) and not w.asked(Do.ARM)
    assert_ended_as_after_an_abort(w)


@pytest.mark.parametrize(
    ("do", "refusal"),
    [(Do.SET_OFFBOARD, "not streaming long enough"), (Do.ARM, "TEMPORARILY_REJECTED: not ready")],
)
def test_offboard_and_a_temporarily_rejected_arm_are_asked_again_every_half_second(do, refusal):
    w = World()
    w.refuse_first(do, "relay1", [Result(False, refusal)] * 3)
    w.run()
    assert w.exit_code == 0 and w.asked(do).count("relay1") == 4
    k = [n for n, a in enumerate(w.actions) if a.request and a.request.do is do][:4]
    assert [w.actions[n + 1].sleep_s for n in k] == [0.5, 0.5, 0.5, 0.0]


@pytest.mark.parametrize(
    ("do", "relay", "why", "armed"),
    [
        (Do.SET_OFFBOARD, "relay2", "relay2: OFFBOARD refused: PX4 said no", []),
        (Do.ARM, "relay3", "relay3: arming refused: PX4 said no", ["relay1", "relay2", "relay3"]),
    ],
)
def test_a_refusal_past_its_retries_aborts_and_arms_no_drone_after_it(do, relay, why, armed):
    # OFFBOARD is asked again until the step timeout; arming only on TEMPORARILY_REJECTED
    w = World(step_timeout_s=3.0)
    w.answers[(do, relay)] = Result(False, "PX4 said no")
    w.run()
    assert w.aborted_with() == why
    assert w.asked(Do.ARM) == armed
    assert_ended_as_after_an_abort(w)


def test_no_drone_is_armed_before_every_autopilot_reports_it_would_arm():
    """All or none: drone 2's pre-arm checks fail for a while (PX4 SITL: its EKF not yet
    converged on the vision); nobody is armed meanwhile, then all three back to back."""
    w = World()
    w.drone(1, ready_to_arm=False)
    w.hooks.append(
        when(in_phase(Phase.ARMING, after_s=1.5), lambda w: w.drone(1, ready_to_arm=True))
    )
    w.run()
    assert w.exit_code == 0 and w.asked(Do.ARM) == ["relay1", "relay2", "relay3"]
    k_ready = w.said.index("every autopilot ready to arm")
    arms = [n for n, a in enumerate(w.actions) if a.request and a.request.do is Do.ARM]
    ready_k = next(n for n, a in enumerate(w.actions) if "every autopilot ready to arm" in a.say)
    assert w.walls[arms[0]] - w.walls[ready_k] < 0.2  # at once, once ready
    assert w.walls[ready_k] - w.walls[0] > 1.5
    assert w.said.index("all drones armed in OFFBOARD") > k_ready
    # back to back: the three arms within three steps of the world
    assert w.walls[arms[-1]] - w.walls[arms[0]] <= 3 * TICK_S + 1e-9


def test_an_autopilot_never_ready_to_arm_aborts_with_no_drone_armed():
    w = World(step_timeout_s=3.0)
    w.drone(2, ready_to_arm=False)
    w.run()
    assert w.aborted_with() == (  # step_timeout_s for each of the three drones
        "timed out after 9 s waiting for every autopilot ready to arm (pre-arm checks)"
    )
    assert not w.asked(Do.ARM)
    assert_ended_as_after_an_abort(w)


def test_an_arm_refused_once_others_are_armed_is_asked_again_at_once():
    """A refusal that raced the readiness (drone 3 after 1 and 2 armed) is asked again without
    the half-second pause: the armed drones wait on their stand for it."""
    w = World()
    w.refuse_first(Do.ARM, "relay3", [Result(False, "TEMPORARILY_REJECTED: not ready")] * 2)
    w.run()
    assert w.exit_code == 0 and w.asked(Do.ARM) == ["relay1", "relay2"] + ["relay3"] * 3
    k = [
        n
        for n, a in enumerate(w.actions)
        if a.request and a.request == fs.Request(Do.ARM, "relay3")
    ]
    assert [w.actions[n + 1].sleep_s for n in k[:2]] == [fs.WAIT_PERIOD_S] * 2


def test_an_arm_still_refused_past_the_spread_limit_aborts_and_lands_the_armed_drones():
    w = World()
    w.answers[(Do.ARM, "relay3")] = Result(False, "TEMPORARILY_REJECTED: not ready")
    w.run()
    why = w.aborted_with()
    assert why.startswith("relay3: arming refused ") and "after relay1, relay2 armed" in why, why
    assert "(all or none: landing them): TEMPORARILY_REJECTED: not ready" in why
    arms = [n for n, a in enumerate(w.actions) if a.request and a.request.do is Do.ARM]
    # relay1 armed at arms[0]; the last refusal came after at most the limit and one more try
    assert w.sims[arms[-1]] - w.sims[arms[0]] <= fs.ARM_SPREAD_LIMIT_S + 2 * TICK_S
    assert w.sims[arms[-1]] - w.sims[arms[0]] > fs.ARM_SPREAD_LIMIT_S - 2 * TICK_S
    assert w.asked(Do.LAND) == [""]  # the armed ones (relay1, relay2) are landed
    assert_ended_as_after_an_abort(w)


def test_a_drone_whose_link_degrades_before_arming_is_not_armed():
    w = World()
    w.hooks.append(
        when(
            lambda w, a: a.request is not None and a.request.do is Do.SET_OFFBOARD,
            lambda w: w.drone(1, link=1),
        )
    )
    w.run()
    assert w.aborted_with() == "relay2: not armed: autopilot link DEGRADED"
    assert w.asked(Do.ARM) == ["relay1"]  # the one before it was armed; no drone after it
    assert_ended_as_after_an_abort(w)


# ------------------------------------------------------------------------------ flight aborts
def test_a_link_lost_in_flight_aborts_and_lands_everyone():
    w = World(trajectory_s=10.0)
    silent_s = []

    def silence(w: World) -> None:
        w.silent.add(1)
        silent_s.append(w.wall_s)  # its last status came in the step before

    w.hooks.append(when(in_phase(Phase.FLIGHT, 1.0), silence))
    w.run()
    why = w.aborted_with()
    assert why.startswith("drone 2: no status for 2.") and "(relay2 or its link lost;" in why
    assert "status ages [s] 1: 0.00, 2: 2." in why and why.endswith(", 3: 0.00)"), why
    assert_ended_as_after_an_abort(w)
    land = next(k for k, a in enumerate(w.actions) if a.request and a.request.do is Do.LAND)
    assert w.actions[land].phase is Phase.LANDING
    # lost part_timeout_s after its last status (one step of 0.1 s before the silence began),
    # within a step
    k = next(k for k, a in enumerate(w.actions) if "FLIGHT ABORTED" in " ".join(a.say))
    assert 2.0 < w.walls[k] - (silent_s[0] - 0.1) <= 2.1 + 1e-9


def test_the_landing_names_the_drones_that_may_be_in_the_air_and_no_other():
    """The machine alone decides which drones the landing addresses (drones_to_land): a drone
    reported disarmed is not commanded to land; a drone unheard since arming began is, as
    are the armed ones; the nominal end names every armed drone."""
    w = World(trajectory_s=10.0)

    def fault(w: World) -> None:
        w.drone(0, armed=False, offboard_active=False, flight_mode="AUTO.LAND")  # its failsafe
        w.silent.add(2)  # drone 3 unheard: it may still fly

    w.hooks.append(when(in_phase(Phase.FLIGHT, 1.0), fault))
    w.run()
    assert w.aborted_with() is not None
    lands = [r.drones for r in w.requests if r.do is Do.LAND]
    assert lands and all(d == ("relay2", "relay3") for d in lands), lands
    nominal = World().run()
    assert [r.drones for r in nominal.requests if r.do is Do.LAND] == [
        ("relay1", "relay2", "relay3")
    ]


def test_a_drone_out_of_offboard_in_flight_is_its_failsafe_firing():
    w = World(trajectory_s=10.0)
    w.hooks.append(
        when(
            in_phase(Phase.FLIGHT, 1.0),
            lambda w: w.drone(2, offboard_active=False, flight_mode="AUTO.LAND"),
        )
    )
    w.run()
    assert w.aborted_with() == (
        "drone 3: autopilot left OFFBOARD (mode AUTO.LAND, armed True): its failsafe fired"
    )
    assert_ended_as_after_an_abort(w)


def test_a_silent_controller_in_flight_is_lost():
    w = World(trajectory_s=10.0)
    w.hooks.append(when(in_phase(Phase.FLIGHT, 0.5), lambda w: w.silent.add("controller")))
    w.run()
    why = w.aborted_with()
    assert why.startswith("no controller output for 2.") and why.endswith("(controller lost)")
    assert_ended_as_after_an_abort(w)


def test_the_controllers_descent_aborts_naming_it():
    w = World(trajectory_s=10.0)
    w.hooks.append(
        when(
            in_phase(Phase.FLIGHT, 1.0),
            lambda w: setattr(w, "controller_state", CONTROLLER_DESCEND),
        )
    )
    w.run()
    assert w.aborted_with() == "controller in DESCEND (controlled descent): a message"
    assert_ended_as_after_an_abort(w)


def test_a_flight_that_does_not_finish_times_out():
    w = World(trajectory_s=math.inf, flight_timeout_s=4.0).run()
    assert w.aborted_with() == "flight did not finish within flight_timeout_s"
    assert_ended_as_after_an_abort(w)


def test_the_directors_own_stall_is_not_a_lost_part_but_silence_after_it_is():
    # the director stopped for 2.5 s: every message is older than part_timeout_s when it
    # resumes; they are on their way, the parts are not lost
    w = World(trajectory_s=8.0)

    def stall(w: World) -> None:
        w.wall_s += 2.5

    w.hooks.append(when(in_phase(Phase.FLIGHT, 1.0), stall))
    w.run()
    assert w.exit_code == 0, w.said
    # a stall, then a drone that stays silent: lost part_timeout_s after the director resumed
    w = World(trajectory_s=20.0)
    resumed_s = []

    def stall_and_silence(w: World) -> None:
        w.silent.add(0)
        w.wall_s += 2.5
        resumed_s.append(w.wall_s)

    w.hooks.append(when(in_phase(Phase.FLIGHT, 1.0), stall_and_silence))
    w.run()
    assert w.aborted_with().startswith("drone 1: no status for 2.")
    aborted = next(k for k, a in enumerate(w.actions) if a.phase is Phase.LANDING)
    assert 2.0 <= w.walls[aborted] - resumed_s[0] <= 2.0 + 2 * TICK_S


@pytest.mark.parametrize("phase", [Phase.BRING_UP, Phase.HEALTH, Phase.GO_GATE, Phase.FLIGHT])
def test_a_lost_process_aborts_in_any_phase_before_the_landing(phase):
    w = World(trajectory_s=10.0)
    w.estimate_ok = phase is not Phase.HEALTH  # stays in HEALTH until the process is lost
    w.hooks.append(when(in_phase(phase), lambda w: w.flags.update(process_lost=True)))
    w.run()
    assert w.aborted_with() == fs.PROCESS_DIED
    assert_ended_as_after_an_abort(w)
    assert w.said.count(f"FLIGHT ABORTED: {fs.PROCESS_DIED}") == 1  # once: the landing goes on


def test_a_process_lost_during_the_final_landing_is_no_new_abort():
    w = World()

    def land(r: fs.Request) -> Result:
        w.flags["process_lost"] = True  # e.g. the estimator dies while the robot lands
        return Result(True)

    w.answers[(Do.LAND, "")] = land
    w.run()
    assert w.exit_code == 0 and "flight complete" in w.said
    assert w.asked(Do.LAND) == [""]  # landed once


def test_a_dead_executor_aborts():
    w = World(trajectory_s=10.0)
    w.hooks.append(
        when(in_phase(Phase.FLIGHT, 1.0), lambda w: w.flags.update(executor_alive=False))
    )
    w.run()
    assert w.aborted_with() == fs.EXECUTOR_DIED
    assert_ended_as_after_an_abort(w)


def test_a_failed_final_landing_is_an_abort_and_lands_again():
    w = World()
    calls = []

    def land(r: fs.Request) -> Result:
        calls.append(r)
        return Result(False, error="service /fpr_controller/get_state not available after 5 s")

    w.answers[(Do.LAND, "")] = land
    w.run()
    assert w.aborted_with() == "service /fpr_controller/get_state not available after 5 s"
    assert len(calls) == 2 and w.exit_code == 1
    assert "warning: service /fpr_controller/get_state not available after 5 s" in w.said


# --------------------------------------------------------------------------- operator, go gate
@pytest.mark.parametrize("phase", [Phase.HEALTH, Phase.GO_GATE, Phase.FLIGHT])
def test_an_operators_interrupt_lands_what_flies_disarms_and_exits_130(phase):
    """SIGINT/SIGTERM: no more arming or trajectory; once arming began the drones are landed
    (AUTO.LAND, as after an abort: a drone disarmed in the air falls), then disarmed; before
    it nothing is landed or disarmed. Exit 130, not an abort."""
    w = World(trajectory_s=10.0)
    w.hooks.append(when(in_phase(phase), lambda w: w.flags.update(interrupted=True)))
    w.run()
    assert w.exit_code == 130
    k = next(n for n, a in enumerate(w.actions) if "interrupted" in " ".join(a.say))
    assert "interrupted (SIGINT/SIGTERM): landing and stopping before leaving" in w.said
    after = [a.request.do for a in w.actions[k:] if a.request is not None]
    assert Do.ARM not in after and Do.START_TRAJECTORY not in after
    flying = phase is not Phase.HEALTH
    assert (Do.LAND in after) == flying
    assert after.count(Do.DISARM) == (3 if flying else 0)
    if flying:
        assert after.index(Do.LAND) < after.index(Do.DISARM)
    assert not any(s.startswith("FLIGHT ABORTED") for s in w.said)
    assert not w.seq.interruptible  # a second interrupt is the node's to raise


def test_wait_for_go_hovers_watching_the_parts_until_go():
    w = World(wait_for_go=True, go_name="/fpr_director/go")
    w.hooks.append(when(in_phase(Phase.GO_GATE, 5.0), lambda w: w.flags.update(go=True)))
    w.run()
    assert w.exit_code == 0
    assert (
        "armed and hovering on the first sample: waiting for /fpr_director/go (wait_for_go)"
        in w.said
    )
    assert w.said.index("go given: starting the trajectory") < w.said.index(
        "trajectory started: trajectory clock starts now"
    )
    gates = [a.go_phase for a in w.actions if a.go_phase is not None]
    assert gates == [GoPhase.WAITING, GoPhase.STARTED]
    # a part lost while waiting aborts as in flight
    w = World(wait_for_go=True)
    w.hooks.append(when(in_phase(Phase.GO_GATE, 3.0), lambda w: w.silent.add(2)))
    w.run()
    assert w.aborted_with().startswith("drone 3: no status for 2.0 s")
    assert not w.asked(Do.START_TRAJECTORY)
    assert_ended_as_after_an_abort(w)


def test_no_go_within_the_flight_timeout_aborts():
    w = World(wait_for_go=True, flight_timeout_s=3.0, go_name="/d/go").run()
    assert w.aborted_with() == "no call of /d/go within flight_timeout_s"
    assert not w.asked(Do.START_TRAJECTORY)


def test_the_go_gate_only_moves_forward():
    assert GoPhase.BEFORE.advanced(GoPhase.WAITING) is GoPhase.WAITING
    assert GoPhase.GIVEN.advanced(GoPhase.WAITING) is GoPhase.GIVEN  # go before the hover
    assert GoPhase.GIVEN.advanced(GoPhase.STARTED) is GoPhase.STARTED
    assert GoPhase.WAITING.advanced(None) is GoPhase.WAITING


def test_a_refused_trajectory_start_aborts():
    w = World()
    w.answers[(Do.START_TRAJECTORY, "fpr_controller")] = Result(False, "not configured")
    w.run()
    assert w.aborted_with() == "trajectory refused: not configured"
    assert Phase.FLIGHT not in w.phases()
    assert_ended_as_after_an_abort(w)


# ----------------------------------------------------------------------------------- the end
def test_after_an_abort_a_restarted_relay_is_brought_back_before_the_landing():
    w = World(trajectory_s=10.0)

    def restart_relay2(w: World) -> None:
        w.silent.add(1)
        w.lifecycle["relay2"] = "unconfigured"

    w.hooks.append(when(in_phase(Phase.FLIGHT, 1.0), restart_relay2))
    w.run()
    assert w.aborted_with().startswith("drone 2: no status")
    k = next(n for n, r in enumerate(w.requests) if r.do is Do.LAND)
    back = [(r.target, r.transition) for r in w.requests[:k] if r.do is Do.TRANSITION]
    assert back[-2:] == [("relay2", "configure"), ("relay2", "activate")]
    looks = [r for r in w.requests[:k] if r.do is Do.GET_STATE][-3:]
    # one shared 20 s wait for the restarted relays, not 20 s each
    waits = [r.retry_s for r in looks]
    assert waits[0] == pytest.approx(20.0, abs=0.2) and waits == sorted(waits, reverse=True)
    assert all(w_s >= 2.0 for w_s in waits), waits


def test_disarm_attempts_are_spaced_and_a_missing_relay_is_not_retried():
    """A refused disarm (a real PX4's land detector still saying "not landed") is tried again
    after 1 s, 2 s, then 4 s of the graph's clock, not back to back; a disarm that succeeds is
    not repeated; a relay that is not there is not asked again."""
    w = World(arm=False)
    w.answers[(Do.DISARM, "relay1")] = Result(False, "not landed")
    w.answers[(Do.DISARM, "relay3")] = Result(False, error="service /relay3/arm not available")
    for i, _ in RELAYS:  # armed: each relay is asked (relay1's PX4 never disarms by itself)
        w.drone(i, armed=True)
    w.run()
    assert w.asked(Do.DISARM) == ["relay1"] * 4 + ["relay2", "relay3"]
    asked_at = [w.sims[k] for k, a in enumerate(w.actions) if a.request is not None]
    asked_at = [
        t
        for t, r in zip(asked_at, w.requests, strict=True)
        if r.do is Do.DISARM and r.target == "relay1"
    ]
    gaps = [b - a for a, b in zip(asked_at, asked_at[1:], strict=False)]
    assert fs.DISARM_RETRY_PAUSE_S == (1.0, 2.0, 4.0)
    assert all(g >= p for g, p in zip(gaps, fs.DISARM_RETRY_PAUSE_S, strict=True)), gaps
    assert all(g < p + 0.5 for g, p in zip(gaps, fs.DISARM_RETRY_PAUSE_S, strict=True)), gaps
    assert "warning: relay1: disarm attempt 4 failed: not landed" in w.said
    assert "relay2: disarmed" in w.said
    assert "warning: relay3: disarm: service /relay3/arm not available" in w.said
    assert all(r.timeout_s == 10.0 for r in w.requests if r.do is Do.DISARM)


def test_a_drone_its_autopilot_disarmed_is_not_asked_again():
    """PX4 disarms a landed drone by itself (COM_DISARM_LAND) after refusing the director's
    first disarm: the director sees it in the drone's status and stops asking."""
    w = World(arm=False)

    def refuse_then_disarm_alone(r):
        w.drone(0, armed=False)  # relay1, later, by itself
        return Result(False, "Disarming denied: not landed")

    w.answers[(Do.DISARM, "relay1")] = refuse_then_disarm_alone
    w.drone(0, armed=True)
    w.run()
    assert w.asked(Do.DISARM) == ["relay1"]
    assert "relay1: disarmed (by its autopilot, landed)" in w.said


def test_a_finished_sequence_takes_no_more_steps():
    w = World(arm=False).run()
    assert w.actions[-1].phase is Phase.DONE and w.actions[-1].exit_code == 0
    with pytest.raises(RuntimeError, match="over"):
        w.seq.step(fs.Observations(wall_s=w.wall_s))


def test_a_bad_configuration_is_refused_by_name():
    with pytest.raises(ValueError, match="part_timeout_s"):
        fs.SequenceConfig(lifecycle_nodes=NODES, relays=RELAYS, part_timeout_s=0.0)
    with pytest.raises(ValueError, match="flight_timeout_s"):
        fs.SequenceConfig(lifecycle_nodes=NODES, relays=RELAYS, flight_timeout_s=math.nan)
    with pytest.raises(ValueError, match="settle_s"):
        fs.SequenceConfig(lifecycle_nodes=NODES, relays=RELAYS, settle_s=-1.0)
    with pytest.raises(ValueError, match="a drone index twice"):
        fs.SequenceConfig(lifecycle_nodes=NODES, relays=[(0, "relay1"), (0, "relay2")])
