"""The director's sequence as pure decisions (fpr_bringup.flight_sequence)."""

from types import SimpleNamespace

import pytest

from fpr_bringup.flight_rules import (
    CONTROLLER_DESCEND,
    CONTROLLER_FINISHED,
    CONTROLLER_HOLD,
    CONTROLLER_TRACKING,
    FlightEvent,
    GoPhase,
    Phase,
    bring_up_transitions,
    flight_event,
    part_lost,
    progress_line,
)
from fpr_bringup.flight_sequence import LINK_OK


def test_the_controller_states_are_the_message_constants():
    from fpr_msgs.msg import ControllerDiagnostics as D
    from fpr_msgs.msg import DroneStatus

    assert LINK_OK == DroneStatus.LINK_OK

    assert (CONTROLLER_TRACKING, CONTROLLER_HOLD, CONTROLLER_DESCEND, CONTROLLER_FINISHED) == (
        D.STATE_TRACKING,
        D.STATE_HOLD,
        D.STATE_DESCEND,
        D.STATE_FINISHED,
    )


def test_phases_are_ordered_and_landing_starts_at_landing():
    assert list(Phase) == sorted(Phase)
    assert [p.landing for p in Phase] == [p >= Phase.LANDING for p in Phase]
    assert not Phase.FLIGHT.landing and Phase.TOUCHDOWN.landing
    assert GoPhase.WAITING == "waiting"


def test_a_node_is_brought_up_from_where_it_is_and_an_odd_state_is_named():
    assert bring_up_transitions("unconfigured") == ["configure", "activate"]
    assert bring_up_transitions("inactive") == ["activate"]
    assert bring_up_transitions("active") == []
    with pytest.raises(ValueError, match="'finalized', cannot bring it up"):
        bring_up_transitions("finalized")


def test_a_diagnostic_in_flight_finishes_aborts_or_is_a_hold_logged_once():
    assert flight_event(None, False) is FlightEvent.NONE
    assert flight_event(CONTROLLER_TRACKING, False) is FlightEvent.NONE
    assert flight_event(CONTROLLER_HOLD, False) is FlightEvent.HOLD_ENTERED
    assert flight_event(CONTROLLER_HOLD, True) is FlightEvent.NONE  # still holding: said once
    assert flight_event(CONTROLLER_TRACKING, True) is FlightEvent.HOLD_LEFT
    assert flight_event(CONTROLLER_DESCEND, True) is FlightEvent.DESCEND
    assert flight_event(CONTROLLER_FINISHED, True) is FlightEvent.FINISHED


def _status(armed=True, offboard=True):
    return SimpleNamespace(armed=armed, offboard_active=offboard, flight_mode="OFFBOARD")


def test_a_lost_part_is_named_and_a_healthy_flight_goes_on():
    drones = [(0, "relay1"), (1, "relay2")]
    ok = {0: _status(), 1: _status()}
    assert part_lost(0.1, ok, {0: 0.1, 1: 0.1}, drones, 2.0) is None
    assert "controller lost" in part_lost(2.5, ok, {0: 0.1, 1: 0.1}, drones, 2.0)
    why = part_lost(0.1, {0: _status()}, {0: 0.1}, drones, 2.0)
    assert why == "drone 2: no status for inf s (relay2 or its link lost; status ages [s] 1: 0.10)"
    why = part_lost(0.1, ok, {0: 0.1, 1: 3.0}, drones, 2.0)
    assert why.startswith("drone 2: no status for 3.0 s")
    why = part_lost(0.1, {0: _status(offboard=False), 1: _status()}, {0: 0.1, 1: 0.1}, drones, 2)
    assert why.startswith("drone 1: autopilot left OFFBOARD") and "failsafe fired" in why


def test_progress_line_gives_millimetres_and_newtons():
    line = progress_line(12.5, 30.25, [0.001, -0.002, 0.0005, 0.1], [10.0, 11.25])
    assert line == (
        "t =  12.50 s (wall  30.2 s) | e_xyz = +1.0, -2.0, +0.5 mm | thrust = 10.0, 11.2 N"
    )


def test_the_landing_addresses_only_drones_that_may_be_in_the_air():
    from fpr_bringup.flight_rules import drones_to_land

    drones = [(0, "relay1"), (1, "relay2"), (2, "relay3")]
    up, down = SimpleNamespace(armed=True), SimpleNamespace(armed=False)
    ages = {0: 0.1, 1: 0.1, 2: 0.1}
    # an abort in the bring-up: nobody armed them, nothing to land or disarm
    assert drones_to_land(drones, {}, {}, 2.0, arming_began=False) == []
    assert drones_to_land(drones, {0: down, 1: down, 2: down}, ages, 2.0, False) == []
    # armed by someone else all the same: landed
    assert drones_to_land(drones, {0: down, 1: up, 2: down}, ages, 2.0, False) == ["relay2"]
    # in flight: every armed drone, and once arming began every drone not heard lately
    assert drones_to_land(drones, {0: up, 1: up, 2: up}, ages, 2.0, True) == [
        "relay1",
        "relay2",
        "relay3",
    ]
    stale = {0: 0.1, 1: 5.0}
    assert drones_to_land(drones, {0: down, 1: down}, stale, 2.0, True) == ["relay2", "relay3"]
    # a stale status that said armed still counts (its relay may be back by the landing)
    assert drones_to_land(drones, {0: up}, {0: 9.0}, 2.0, False) == ["relay1"]
