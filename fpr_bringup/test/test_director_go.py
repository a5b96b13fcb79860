"""The director's go gate (wait_for_go) and its duration parameters."""

import math

import pytest

from fpr_bringup.flight_rules import go_answer, positive_seconds


def test_go_is_refused_when_the_director_does_not_wait_for_it():
    ok, msg = go_answer(False, "waiting")
    assert not ok and "wait_for_go is false" in msg


def test_go_is_taken_before_and_during_the_hover_only_once():
    assert go_answer(True, "before") == (
        True,
        "go noted: the trajectory starts once the drones are armed and settled",
    )
    ok, msg = go_answer(True, "waiting")
    assert ok and "starts now" in msg
    ok, msg = go_answer(True, "given")
    assert not ok and "already given" in msg
    ok, msg = go_answer(True, "started")
    assert not ok and "already started" in msg


def test_step_timeout_takes_an_int_from_a_graph_variable_and_names_bad_values():
    assert positive_seconds("step_timeout_s", 240) == 240.0
    assert positive_seconds("step_timeout_s", 2.5) == 2.5
    for bad in (0, -1.0, math.nan, math.inf, "60", True):
        with pytest.raises(ValueError, match="step_timeout_s"):
            positive_seconds("step_timeout_s", bad)
